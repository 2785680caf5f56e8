"""The Push-T studies: one module per command of ``python -m minipusht``, registered in ``NAMES``.

Each study module declares one ``STUDY = Study(...)``: its name, the claim IDs of CLAIMS.md it
tests, the paper's numbers it compares with, the zoo entries it evaluates (``needs``; the
recipe search has none: it trains its own runs), its ``run`` and every option of its command
with its default. ``python -m minipusht`` builds one sub-command per registered study from
that declaration alone, and ``STUDY(**options)`` runs it from Python with the same defaults.
``run`` itself takes every option by keyword and declares no default, so the command line and
a call from Python cannot disagree. Code several studies share is in ``common``.
"""

from __future__ import annotations

import argparse
import importlib
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass, field
from typing import Any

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


@dataclass(frozen=True)
class Option:
    """One option of a study's command beyond every study's, passed to its ``run`` as the
    keyword ``dest`` (``--dest-with-dashes`` on the command line). ``flag``: a switch
    (``store_true``, default False); ``nargs="+"``: a list, handed to ``run`` as a tuple;
    ``only_reads``: when set the command trains nothing (it prints results, or draws a figure
    from them), so it records no run."""

    dest: str
    default: Any = None
    help: str = ""
    type: Callable[[str], Any] | None = None
    choices: Sequence | None = None
    nargs: str | None = None
    flag: bool = False
    only_reads: bool = False

    def __post_init__(self) -> None:
        if self.flag and self.default not in (None, False):
            raise ValueError(f"--{self.dest} is a switch: its default is off")
        if self.flag:
            object.__setattr__(self, "default", False)  # what argparse's store_true gives

    def add_to(self, parser: argparse.ArgumentParser) -> None:
        name = "--" + self.dest.replace("_", "-")
        if self.flag:
            parser.add_argument(name, action="store_true", help=self.help)
            return
        kwargs = {"type": self.type, "choices": self.choices, "nargs": self.nargs}
        default = list(self.default) if self.nargs and self.default is not None else self.default
        parser.add_argument(
            name,
            default=default,
            help=self.help or None,
            **{k: v for k, v in kwargs.items() if v is not None},
        )

    def value(self, given: Any) -> Any:
        """``given`` as ``run`` takes it (a list option as a tuple)."""
        return tuple(given) if self.nargs and given is not None else given


@dataclass(frozen=True)
class Study:
    """A study: what it tests, what it needs, how it runs and with which options.

    ``run(*, seeds, jobs, out_dir, progress, [episodes,] **options)`` writes the study's CSVs
    and figures to ``common.out_dir(name, out_dir)`` and returns its rows; ``episodes=None``
    declares a study that runs no closed-loop episodes, so it gets no ``--episodes``.
    ``needs(seed)`` lists the zoo entries of one training seed (None: it trains its own runs,
    inside its own tasks, so it gets no ``--scheduler`` either). ``untrained(seed)`` names what
    else the study would train for that seed, beyond the zoo, because it is neither shipped nor
    cached (e.g. policies on data the study makes first); ``zoo --list`` lists it as missing.
    """

    name: str
    summary: str  # its line in ``--help``
    run: Callable[..., Any]
    claims: tuple[str, ...] = ()
    paper: Mapping = field(default_factory=dict)  # the paper's numbers it compares with
    needs: Callable[[int], list] | None = None
    untrained: Callable[[int], list[str]] | None = None
    description: str | None = None  # ``--help``'s description, when not the default one
    seeds: tuple[int, ...] = (0,)
    jobs: int = 2
    episodes: int | None = 100
    options: tuple[Option, ...] = ()

    def help_line(self) -> str:
        """``"E3: policy Lipschitz constants at critical states"``: claims, then the summary."""
        claims = "/".join(self.claims)
        return f"{claims}: {self.summary}" if claims else self.summary

    def defaults(self) -> dict[str, Any]:
        """Every keyword of ``run`` with its declared default."""
        out = {"seeds": self.seeds, "jobs": self.jobs, "out_dir": None, "progress": True}
        if self.episodes is not None:
            out["episodes"] = self.episodes
        return out | {o.dest: o.value(o.default) for o in self.options}

    def __call__(self, **given: Any) -> Any:
        """``run`` with ``given`` over the declared defaults; a keyword the study does not
        declare is a ``TypeError`` (it would be ignored)."""
        defaults = self.defaults()
        unknown = set(given) - set(defaults)
        if unknown:
            raise TypeError(f"study {self.name} takes no {', '.join(sorted(unknown))}")
        return self.run(**defaults | given)

    def from_args(self, args: argparse.Namespace) -> Any:
        """Run with the options parsed by the command line of ``add_to``."""
        given = {"seeds": tuple(args.seeds), "jobs": args.jobs, "out_dir": args.out,
                 "progress": not args.quiet}  # fmt: skip
        if self.episodes is not None:
            given["episodes"] = args.episodes
        return self(**given | {o.dest: o.value(getattr(args, o.dest)) for o in self.options})

    def records_run(self, args: argparse.Namespace) -> bool:
        """Whether the command ``args`` ran the study (False when an ``only_reads`` option is
        set: it wrote nothing, so no ``<name>_run.txt``)."""
        return not any(o.only_reads and getattr(args, o.dest) for o in self.options)

    def add_to(self, parser: argparse.ArgumentParser) -> None:
        """Every study's options (``--out``, ``--seeds``, ``--jobs``, ``--episodes`` where it
        runs episodes) with this study's defaults; its own are ``options``."""
        from toyexp.plumbing import cli

        parser.add_argument(
            "--out", default=None, help=f"results folder (default: outputs/minipusht/{self.name})"
        )
        parser.add_argument("--seeds", type=cli.SEED, nargs="+", default=list(self.seeds),
                            help="training seeds (seed 0's policies ship)")  # fmt: skip
        parser.add_argument("--jobs", type=cli.JOBS, default=self.jobs,
                            help="policies trained at once (processes; 2 cores)")  # fmt: skip
        if self.episodes is not None:
            parser.add_argument(
                "--episodes",
                type=int,
                default=self.episodes,
                help="closed-loop episodes (on the test states)",
            )


def get(name: str) -> Study:
    """The declared ``Study`` of ``name``."""
    if name not in NAMES:
        raise ValueError(f"unknown study {name!r}; valid: {', '.join(NAMES)}")
    return importlib.import_module(f"minipusht.studies.{name}").STUDY


def with_zoo() -> list[str]:
    """The studies that evaluate zoo policies (all but the recipe search)."""
    return [name for name in NAMES if get(name).needs is not None]


def needs(name: str, seeds: tuple[int, ...] = (0,)) -> list:
    """The zoo entries study ``name`` evaluates (one set per seed in ``seeds``)."""
    if name not in with_zoo():
        raise ValueError(f"unknown study {name!r}; valid: {', '.join(with_zoo())}")
    return [e for seed in seeds for e in get(name).needs(seed)]
