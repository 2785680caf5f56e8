"""Setup for the whole suite: the unit tests in tests/ and the tutorial notebooks nbval executes.

``python -m pytest`` runs on pytest-xdist workers (``-n auto --dist loadgroup`` in
pyproject.toml), as many as there are cores, at most ``MAX_WORKERS``. Under ``loadgroup`` every
test is scheduled on its own except those marked ``xdist_group(name)``, which run together, in
order, on one worker: a notebook's cells (each cell is a test, and they share one kernel), and
the tests of a module that share an expensive module-scoped fixture (``pytestmark`` in that
module). ``-n 0`` runs everything in this one process (``--pdb`` does so by itself).

Heavy notebooks are marked ``slow`` here, so that ``-m "not slow"`` leaves them out whole.
"""

import os
from pathlib import Path

import pytest

from tutorial.checks import QUICK_ENV

# One OpenMP / BLAS thread in every process the suite starts (the notebooks' kernels, the
# command-line subprocesses, the cluster's workers): the xdist workers already share the cores,
# and the tiny networks run fastest on one thread each. Set before torch is first imported.
for _variable in ("OMP_NUM_THREADS", "MKL_NUM_THREADS", "OPENBLAS_NUM_THREADS"):
    os.environ.setdefault(_variable, "1")

# The tiny budget of the graders that train for minutes (the Push-T lab of notebook 06): under
# the suite, in the tests and in the notebooks' kernels (which inherit this environment), they
# check their machinery and grade no score. `TUTORIAL_QUICK=0 python -m pytest ...` runs the
# full lab; `python -m tutorial.grade` always does.
os.environ.setdefault(QUICK_ENV, "1")

# The suite is sized for the project's two-core machines: every worker imports torch and
# collects the whole suite, and the notebooks' kernels come on top of the workers.
MAX_WORKERS = 2

# The notebooks with a cell that runs for more than the slow marker's ~20 s (--durations shows
# the cells' times): 01 fits the ten objectives and its solutions run the flow and MIP labs and
# the capstone's describe (each a slow test of its own); 02 trains its sin(1/x) networks; 03
# trains its toy networks; 06 evaluates the shipped Push-T policies over many episodes. The
# quick suite skips each of them whole, since a notebook's cells share one kernel.
SLOW_NOTEBOOKS = frozenset(
    {
        "tutorial/01_objectives.ipynb",
        "tutorial/solutions/01_objectives.ipynb",
        "tutorial/02_expressivity.ipynb",
        "tutorial/03_manifold_adherence.ipynb",
        "tutorial/06_minipusht.ipynb",
    }
)


@pytest.hookimpl(optionalhook=True)
def pytest_xdist_auto_num_workers(config: pytest.Config) -> int | None:
    """``-n auto``: one worker per core this process may use, at most ``MAX_WORKERS``
    (``PYTEST_XDIST_AUTO_NUM_WORKERS`` still overrides it)."""
    if os.environ.get("PYTEST_XDIST_AUTO_NUM_WORKERS"):
        return None  # xdist's own hook reads it
    return max(1, min(MAX_WORKERS, len(os.sched_getaffinity(0))))


def pytest_collection_modifyitems(config: pytest.Config, items: list[pytest.Item]) -> None:
    """Keep each notebook's cells on one worker (and mark the heavy notebooks ``slow``); put
    the ungrouped ``slow`` tests first, so that the longest single tests start early rather
    than leaving one worker busy at the end."""
    root = Path(str(config.rootpath))
    for item in items:
        if item.path.suffix == ".ipynb":
            notebook = item.path.relative_to(root).as_posix()
            item.add_marker(pytest.mark.xdist_group(notebook))
            if notebook in SLOW_NOTEBOOKS:
                item.add_marker(pytest.mark.slow)
    items.sort(key=_slow_single_first)  # stable: otherwise the collection order stays


def _slow_single_first(item: pytest.Item) -> bool:
    """Sort key: False (first) for a ``slow`` test that is not part of an ``xdist_group``."""
    grouped = item.get_closest_marker("xdist_group") is not None
    return grouped or item.get_closest_marker("slow") is None
