"""Grade a student's copy of a tutorial notebook: ``python -m tutorial.grade NOTEBOOK [...]``.

Each notebook is executed top to bottom in a fresh kernel (nbclient; its folder as working
directory, the project importable, every cell run even after an error). Its exercises are the
``run(check_...)`` calls of its code cells; ``tutorial.checks.run`` reports each outcome through
a JSON-lines file (``TUTORIAL_GRADE_LOG``) and runs in strict mode (``TUTORIAL_STRICT=1``). One
line per exercise is printed:

* ``passed``;
* ``wrong: <the grader's hint>`` (a failed check, or the exception the answer raised);
* ``not attempted`` (the stub still raises ``NotImplementedError``);
* ``not run: <why>`` (the check cell never reported: the kernel died, the notebook timed out, or
  the check cell raised before calling the check).

then each notebook's and the overall total. Exit status: 0 when every exercise of every notebook
passed, 1 otherwise, 2 (one line on stderr) when a notebook cannot be read.

A grade is always of the full coursework: the kernel never gets ``TUTORIAL_QUICK`` (the tiny
budget of the test suite, under which the Push-T lab of notebook 06 grades no score), so that
lab trains for minutes, and the default time allowed per notebook covers it.

The grade is only as trustworthy as the kernel: a notebook can rewrite ``run`` or the log file.
An instructor reads the notebook too.
"""

import argparse
import json
import re
import sys
import tempfile
from dataclasses import dataclass, field
from pathlib import Path

from tutorial.checks import LOG_ENV, STRICT_ENV
from tutorial.execute import KERNEL_DIED, execute, kernel_env, read

#: an exercise is a call ``run(check_x, ...)`` (``run(module.check_x, ...)`` too)
EXERCISE = re.compile(r"\brun\(\s*(?:\w+\.)*(check_\w+)")
#: seconds per notebook: enough for 06, whose Push-T lab trains a policy (its text: the minutes)
DEFAULT_TIMEOUT = 1800.0


@dataclass
class Grade:
    notebook: str
    #: exercise -> (outcome, hint), in the notebook's order
    outcomes: dict[str, tuple[str, str]] = field(default_factory=dict)

    @property
    def passed(self) -> int:
        return sum(outcome == "passed" for outcome, _ in self.outcomes.values())

    @property
    def ok(self) -> bool:
        return bool(self.outcomes) and self.passed == len(self.outcomes)


def exercises(nb) -> dict[str, int]:
    """The check names of the notebook's ``run(check_...)`` calls, each once, in order, with the
    index of the (first) cell that calls it."""
    found: dict[str, int] = {}
    for index, cell in enumerate(nb.cells):
        if cell.cell_type == "code":
            for name in EXERCISE.findall(cell.source):
                found.setdefault(name, index)
    return found


def _records(log: Path) -> dict[str, tuple[str, str]]:
    out = {}
    if log.exists():
        for line in log.read_text(encoding="utf-8").splitlines():
            try:
                rec = json.loads(line)
                out[rec["exercise"]] = (rec["outcome"], rec.get("hint", ""))
            except (ValueError, KeyError, TypeError):
                continue  # a line the kernel did not finish writing
    return out


def grade(path: str, nb, timeout: float = DEFAULT_TIMEOUT) -> Grade:
    """Execute ``nb`` (read from ``path``) in a fresh strict kernel and collect its outcomes."""
    names = exercises(nb)
    result = Grade(path)
    ran: dict[int, str] = {}  # cell index -> the error it raised ("" if none)
    with tempfile.TemporaryDirectory(prefix="tutorial-grade-") as tmp:
        log = Path(tmp) / "outcomes.jsonl"
        env = kernel_env(**{STRICT_ENV: "1", LOG_ENV: str(log)})
        stopped = execute(path, nb, env, timeout, on_cell=ran.__setitem__)
        records = _records(log)
    why = stopped or "the notebook's execution stopped before its check cell"
    if stopped == KERNEL_DIED:
        why = "the kernel died before its check cell ran"
    for name, index in names.items():
        if name in records:
            result.outcomes[name] = records[name]
        elif index in ran:
            error = f" ({ran[index]})" if ran[index] else ""
            result.outcomes[name] = ("not run", f"its check cell failed before the check{error}")
        else:
            result.outcomes[name] = ("not run", why)
    return result


def report(result: Grade) -> list[str]:
    lines = [result.notebook]
    if not result.outcomes:
        lines.append("  no exercises: the notebook has no run(check_...) call")
    for name, (outcome, message) in result.outcomes.items():
        detail = f": {message}" if outcome in ("wrong", "not run") else ""
        lines.append(f"  {name}: {outcome}{detail}")
    lines.append(f"  {result.passed}/{len(result.outcomes)} passed")
    return lines


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(
        prog="python -m tutorial.grade",
        description=(
            "Grade students' copies of the tutorial notebooks. Each notebook is executed in a "
            "fresh kernel (its folder as working directory, the project importable, every cell "
            "run); one line per exercise (each run(check_...) call) says passed, wrong: <hint>, "
            "not attempted or not run: <why>. Exit status 0 only when every exercise passed, 1 "
            "otherwise, 2 when a notebook cannot be read."
        ),
    )
    parser.add_argument("notebooks", nargs="+", metavar="NOTEBOOK", help="a .ipynb file")
    parser.add_argument(
        "--timeout", type=float, default=DEFAULT_TIMEOUT, metavar="SECONDS",
        help=f"time allowed per notebook (default {DEFAULT_TIMEOUT:g}); exercises not reached "
        "by then are 'not run'",
    )  # fmt: skip
    args = parser.parse_args(argv)
    try:
        notebooks = [(path, read(path)) for path in args.notebooks]
    except ValueError as exc:
        print(f"python -m tutorial.grade: {exc}", file=sys.stderr)
        return 2
    results = []
    for path, nb in notebooks:
        results.append(grade(path, nb, args.timeout))
        print("\n".join(report(results[-1])), flush=True)
    passed, total = sum(r.passed for r in results), sum(len(r.outcomes) for r in results)
    print(f"total: {passed}/{total} exercises passed in {len(results)} notebook(s)")
    return 0 if all(r.ok for r in results) else 1


if __name__ == "__main__":
    sys.exit(main())
