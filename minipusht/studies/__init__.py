"""The Push-T studies: one module per command of ``python -m minipusht`` (``NAMES``).

Every study module declares
- ``CLAIMS`` (the claim IDs of CLAIMS.md it tests) and ``SUMMARY`` (its line in ``--help``);
- ``PAPER``: the paper's numbers it compares with (empty for a qualitative claim);
- ``needs(seed)``: the zoo entries it evaluates (``recipe`` has none: it trains its own runs);
- ``run(seeds, jobs, episodes, out_dir, progress) -> rows``: the study itself, writing its
  CSVs and figures to ``out_dir`` (default ``outputs/minipusht/<name>/``, ``common.out_dir``);
- optionally ``add_arguments(parser)`` and ``cli(args)`` for options beyond every study's
  (``--out``, ``--seeds``, ``--jobs``, ``--episodes``, ``--threads``, ``--quiet``; ``cli``
  returns False when it wrote nothing), ``DESCRIPTION`` for ``--help``, and ``SEEDS``, ``JOBS``
  for other defaults than seed 0 and two jobs.

Code several studies share is in ``common``.
"""

from __future__ import annotations

import importlib
from types import ModuleType

NAMES = (
    "p1",
    "recipe",
    "lipschitz",
    "mean_action",
    "deterministic",
    "clusters",
    "diversity",
    "off_manifold",
    "stabilise",
    "nfe",
    "variants",
    "loss",
    "knn",
    "chunk",
    "quality",
    "precision",
    "shortcuts",
    "reduction",
)


def get(name: str) -> ModuleType:
    """The module of study ``name``."""
    if name not in NAMES:
        raise ValueError(f"unknown study {name!r}; valid: {', '.join(NAMES)}")
    return importlib.import_module(f"minipusht.studies.{name}")


def with_zoo() -> list[str]:
    """The studies that evaluate zoo policies (all but the recipe search)."""
    return [name for name in NAMES if hasattr(get(name), "needs")]


def needs(name: str, seeds: tuple[int, ...] = (0,)) -> list:
    """The zoo entries study ``name`` evaluates (one set per seed in ``seeds``)."""
    if name not in with_zoo():
        raise ValueError(f"unknown study {name!r}; valid: {', '.join(with_zoo())}")
    return [e for seed in seeds for e in get(name).needs(seed)]


def help_line(module: ModuleType) -> str:
    """``"E3: policy Lipschitz constants at critical states"``: claims, then the summary."""
    claims = "/".join(module.CLAIMS)
    return f"{claims}: {module.SUMMARY}" if claims else module.SUMMARY
