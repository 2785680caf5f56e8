"""Check cells for the coursework exercises at the end of each notebook.

Each exercise in a notebook is a stub that raises ``NotImplementedError`` until a student fills it
in; the cell after it calls ``run(check_x, student_answer)``. A check compares the answer with the
reference implementation in the library and raises ``AssertionError`` with a hint when it is
wrong.

An exercise not yet attempted is, by default, reported and skipped, so that the notebooks as
committed (stubs in place) run top to bottom while a student works through them. In *strict*
mode "not attempted" is a failure (``run`` raises ``NotAttempted``). Strict mode is on when
``strict()`` was called in the kernel (the first code cell of every notebook under
``tutorial/solutions/`` does, so that a stub left in a reference answer fails CI) or when the
environment variable ``TUTORIAL_STRICT`` is ``1`` (the grading command, ``python -m
tutorial.grade``, sets it for the kernel it starts).

When ``TUTORIAL_GRADE_LOG`` names a file, ``run`` appends one JSON line per check to it: the
exercise, its outcome (``passed``, ``wrong`` or ``not attempted``) and the hint. That is how the
grading command learns each exercise's outcome from the kernel.

An ungraded exercise (notebook 03's appendix) is checked with ``practice`` instead of ``run``:
the same outcomes, printed, but never logged, so the grading command neither sees nor counts
it, and an untouched stub is a failure only where ``strict()`` was called in the kernel (the
solutions notebooks), not under the grading command.

A grader that trains for minutes (the Push-T lab of notebook 06) has a *tiny budget* for the
test suite: when the environment variable ``TUTORIAL_QUICK`` is ``1`` (``conftest.py`` sets it
for every test and notebook run; ``quick()`` reads it) it checks the machinery and says that it
graded no score. The grading command never passes it to the kernel it starts.

One module per notebook (``tutorial/checks/<topic>.py``) holds that notebook's check functions.
"""

import json
import os
from collections.abc import Callable
from typing import Any

STRICT_ENV = "TUTORIAL_STRICT"
LOG_ENV = "TUTORIAL_GRADE_LOG"
QUICK_ENV = "TUTORIAL_QUICK"
_strict = False


class NotAttempted(AssertionError):
    """Raised by ``run`` in strict mode for an exercise whose stub is still in place."""


def strict(on: bool = True) -> None:
    """Turn strict mode on (or off) in this kernel: "not attempted" becomes a failure."""
    global _strict
    _strict = on


def is_strict() -> bool:
    return _strict or os.environ.get(STRICT_ENV) == "1"


def quick() -> bool:
    """Whether the graders that train for minutes run on their tiny budget (``QUICK_ENV``)."""
    return os.environ.get(QUICK_ENV) == "1"


def hint(exc: BaseException) -> str:
    """One line: the assertion's message, or the exception's type and message."""
    text = str(exc) if isinstance(exc, AssertionError) else f"{type(exc).__name__}: {exc}"
    return " ".join(text.split()) or type(exc).__name__


def _record(name: str, outcome: str, message: str = "") -> None:
    path = os.environ.get(LOG_ENV)
    if path:
        with open(path, "a", encoding="utf-8") as log:
            log.write(json.dumps({"exercise": name, "outcome": outcome, "hint": message}) + "\n")


def run(check: Callable[..., Any], *answer: Any) -> bool:
    """Run ``check(*answer)``; print the outcome. Returns True when the check passed.

    ``NotImplementedError`` (the untouched stub) means "not attempted": reported and not a
    failure, except in strict mode, where it raises ``NotAttempted``. Any other exception,
    including a failed assertion, propagates so the cell shows the error.
    """
    name = check.__name__
    try:
        check(*answer)
    except NotImplementedError:
        _record(name, "not attempted")
        if is_strict():
            raise NotAttempted(
                f"{name}: not attempted (the stub still raises NotImplementedError); in strict "
                "mode every exercise must pass"
            ) from None
        print(f"{name}: not attempted yet (the stub still raises NotImplementedError).")
        return False
    except Exception as exc:
        _record(name, "wrong", hint(exc))
        raise
    _record(name, "passed")
    print(f"{name}: passed.")
    return True


def practice(check: Callable[..., Any], *answer: Any) -> bool:
    """``run`` for an ungraded exercise: ``check(*answer)``, the outcome printed, nothing logged
    for the grading command. An untouched stub is "not attempted yet", a failure
    (``NotAttempted``) only after ``strict()`` in this kernel; a wrong answer raises as in
    ``run``. Returns True when the check passed."""
    name = check.__name__
    try:
        check(*answer)
    except NotImplementedError:
        if _strict:
            raise NotAttempted(f"{name}: not attempted (practice, but strict() is on)") from None
        print(f"{name}: not attempted yet (practice, not graded).")
        return False
    print(f"{name}: passed (practice, not graded).")
    return True
