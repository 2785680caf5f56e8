"""Check cells for the coursework exercises at the end of each notebook.

Each exercise in a notebook is a stub that raises ``NotImplementedError`` until a student fills it
in; the cell after it calls ``run(check_x, student_answer)``. A check compares the answer with the
reference implementation in the library and raises ``AssertionError`` with a hint when it is
wrong. An exercise not yet attempted is reported and skipped, so the notebooks as committed (stubs
in place) run top to bottom; the notebooks under ``tutorial/solutions/`` fill every stub and must
pass every check, which CI verifies.

One module per notebook (``tutorial/checks/<topic>.py``) holds that notebook's check functions.
"""

from collections.abc import Callable
from typing import Any


def run(check: Callable[..., Any], *answer: Any) -> bool:
    """Run ``check(*answer)``; print the outcome. Returns True when the check passed.

    ``NotImplementedError`` (the untouched stub) means "not attempted" and is not a failure;
    any other exception, including a failed assertion, propagates so the cell shows the error.
    """
    try:
        check(*answer)
    except NotImplementedError:
        print(f"{check.__name__}: not attempted yet (the stub still raises NotImplementedError).")
        return False
    print(f"{check.__name__}: passed.")
    return True
