"""Execute a notebook in a fresh kernel: the one way ``tutorial.grade`` and ``tutorial.timing``
run a notebook outside the test suite.

The kernel gets the notebook's folder as working directory and the project on its
``PYTHONPATH``; every cell runs even after an error (``allow_errors``), within one time budget
for the whole notebook. ``TUTORIAL_QUICK`` (the test suite's tiny budget) is never passed on:
outside the suite a notebook runs its full coursework.
"""

import math
import os
import time
from collections.abc import Callable
from pathlib import Path

from tutorial.checks import QUICK_ENV

ROOT = Path(__file__).resolve().parents[1]
#: what ``execute`` returns when the kernel died
KERNEL_DIED = "the kernel died"


def read(path: str):
    """The notebook at ``path``; ``ValueError`` with one line if it cannot be read."""
    import nbformat

    try:
        return nbformat.read(path, as_version=4)
    except FileNotFoundError:
        raise ValueError(f"no such notebook: {path}") from None
    except (OSError, ValueError, nbformat.reader.NotJSONError) as exc:
        reason = " ".join(str(exc).split())[:200]
        raise ValueError(f"cannot read {path} as a notebook: {reason}") from None


def kernel_env(**extra: str) -> dict[str, str]:
    """This process's environment with the project importable, ``extra`` set and the test
    suite's tiny budget removed."""
    env = dict(os.environ)
    env["PYTHONPATH"] = os.pathsep.join(filter(None, [str(ROOT), env.get("PYTHONPATH")]))
    env.pop(QUICK_ENV, None)
    env.update(extra)
    return env


def execute(
    path: str,
    nb,
    env: dict[str, str],
    timeout: float,
    on_cell: Callable[[int, str], None] | None = None,
) -> str | None:
    """Run every cell of ``nb`` (read from ``path``; outputs are written into ``nb``).

    ``on_cell(index, error)`` is called after each cell with the name of the exception it
    raised ("" if none). Returns ``None`` when the notebook ran to its end, else one line saying
    why it stopped (the budget of ``timeout`` seconds ran out, or the kernel died).
    """
    from nbclient import NotebookClient
    from nbclient.exceptions import CellTimeoutError, DeadKernelError

    deadline = time.monotonic() + timeout

    def remaining(_cell) -> int:  # nbclient's per-cell timeout: what is left of the budget
        return max(1, math.ceil(deadline - time.monotonic()))

    def executed(cell, cell_index, execute_reply) -> None:
        content = (execute_reply or {}).get("content", {})
        error = content.get("ename", "error") if content.get("status") == "error" else ""
        if on_cell is not None:
            on_cell(cell_index, error)

    client = NotebookClient(
        nb, timeout_func=remaining, allow_errors=True, kernel_name="python3",
        resources={"metadata": {"path": str(Path(path).resolve().parent)}},
        on_cell_executed=executed,
    )  # fmt: skip
    try:
        client.execute(env=env)
    except CellTimeoutError:
        return f"the notebook did not finish within {timeout:g} s"
    except DeadKernelError:
        return KERNEL_DIED
    return None
