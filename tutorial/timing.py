"""Measure what each tutorial notebook costs to run: ``python -m tutorial.timing [NOTEBOOK ...]``.

Each notebook is executed top to bottom in a fresh kernel (``tutorial.execute``, as the grading
command does: the full coursework, never the test suite's tiny budget), once as committed
(``FULL = False``) and, with ``--full``, once more with its ``FULL = False`` line set to
``FULL = True``. One row per run goes to ``timing.csv`` in ``--out``:

* ``wall_s``: seconds from the kernel's start to the end of its last cell;
* ``cpu_s``: the CPU seconds of the kernel and of the processes it started and waited for
  (``resource.getrusage`` of ``RUSAGE_SELF`` and ``RUSAGE_CHILDREN``, read in a last cell).
  CPU time hardly moves with what else the machine runs, wall time does: the course map's
  minutes come from ``cpu_s`` (a notebook that uses both cores reads ``cpu_s / wall_s`` ~ 2);
* ``load_before``: the one-minute load average when the run started, so that a wall time taken
  beside other work says so;
* ``errors``: cells that raised (a student copy's stubs raise nothing: its check cells report
  "not attempted yet" and the notebook runs on).

Default notebooks: every student copy (``tutorial/0*.ipynb``) and every solutions copy
(``tutorial/solutions/0*.ipynb``): the difference is the cost of a finished student's check
cells (the Push-T lab of 06 trains a policy for minutes). ``run.txt`` records the command, the
commit and the machine.
"""

import argparse
import json
import os
import re
import sys
import time
from pathlib import Path

from tutorial.execute import ROOT, execute, kernel_env, read

#: the last cell appended to each notebook: the kernel's own and its children's CPU seconds
RUSAGE_CELL = (
    "import json as _json, resource as _resource\n"
    "_self = _resource.getrusage(_resource.RUSAGE_SELF)\n"
    "_kids = _resource.getrusage(_resource.RUSAGE_CHILDREN)\n"
    "print(_json.dumps({'cpu_s': _self.ru_utime + _self.ru_stime"
    " + _kids.ru_utime + _kids.ru_stime}))\n"
)
FULL_OFF, FULL_ON = "FULL = False", "FULL = True"
FULL_LINE = re.compile(f"^{FULL_OFF}", re.MULTILINE)  # at the start of any line of a cell
#: seconds per notebook run (06 with FULL = True retrains five Push-T policies)
DEFAULT_TIMEOUT = 7200.0


def default_notebooks() -> list[Path]:
    tutorial = ROOT / "tutorial"
    return sorted(tutorial.glob("0*.ipynb")) + sorted((tutorial / "solutions").glob("0*.ipynb"))


def set_full(nb) -> bool:
    """Turn the notebook's ``FULL = False`` line (a line of a code cell that starts with it,
    wherever the line is in its cell) into ``FULL = True``; False if it has none."""
    for cell in nb.cells:
        if cell.cell_type == "code":
            cell.source, found = FULL_LINE.subn(FULL_ON, cell.source, count=1)
            if found:
                return True
    return False


def measure(path: Path, full: bool, timeout: float, keep: Path | None = None) -> dict | None:
    """One timed run of the notebook at ``path``; None when ``full`` and it has no FULL line.
    ``keep``: write the executed notebook there (``<stem>[_full].ipynb``, parents' names
    joined for the solutions copies), to read what its cells printed."""
    import nbformat

    nb = read(str(path))
    if full and not set_full(nb):
        return None
    nb.cells.append(nbformat.v4.new_code_cell(RUSAGE_CELL))
    errors: list[int] = []

    def on_cell(index: int, error: str) -> None:
        if error and index < len(nb.cells) - 1:
            errors.append(index)

    load_before = os.getloadavg()[0]
    start = time.monotonic()
    stopped = execute(str(path), nb, kernel_env(), timeout, on_cell=on_cell)
    wall = time.monotonic() - start
    if keep is not None:
        keep.mkdir(parents=True, exist_ok=True)
        stem = f"{path.parent.name}_{path.stem}" if path.parent.name == "solutions" else path.stem
        nbformat.write(nb, keep / f"{stem}{'_full' * full}.ipynb")
    cpu = float("nan")
    for output in nb.cells[-1].get("outputs", []):
        if output.get("name") == "stdout":
            cpu = json.loads(output["text"].strip().splitlines()[-1])["cpu_s"]
    return {
        "notebook": path.relative_to(ROOT).as_posix() if path.is_relative_to(ROOT) else str(path),
        "full": full,
        "wall_s": round(wall, 1),
        "cpu_s": round(cpu, 1),
        "load_before": round(load_before, 2),
        "errors": " ".join(map(str, errors)),
        "stopped": stopped or "",
    }


def main(argv: list[str] | None = None) -> int:
    from tqdm import tqdm

    from toyexp.plumbing.records import write_csv, write_run_txt

    parser = argparse.ArgumentParser(
        prog="python -m tutorial.timing",
        description="Execute each notebook in a fresh kernel and record its wall and CPU time "
        "(timing.csv and run.txt in --out). Default: every student and solutions notebook.",
    )
    parser.add_argument("notebooks", nargs="*", metavar="NOTEBOOK", help="a .ipynb file")
    parser.add_argument("--full", action="store_true", help="also run each with FULL = True")
    parser.add_argument("--out", default="outputs/tutorial",
                        help="results folder (default outputs/tutorial; the committed table: "
                        "--out tutorial/results)")  # fmt: skip
    parser.add_argument("--timeout", type=float, default=DEFAULT_TIMEOUT, metavar="SECONDS",
                        help=f"time allowed per run (default {DEFAULT_TIMEOUT:g})")  # fmt: skip
    parser.add_argument("--keep", action="store_true",
                        help="also write each executed notebook to --out/executed/")  # fmt: skip
    parser.add_argument("--quiet", action="store_true", help="no progress bar")
    args = parser.parse_args(argv)
    paths = [Path(p).resolve() for p in args.notebooks] or default_notebooks()
    try:
        for path in paths:
            read(str(path))
    except ValueError as exc:
        parser.exit(2, f"python -m tutorial.timing: {exc}\n")
    runs = [(path, full) for path in paths for full in ((False, True) if args.full else (False,))]
    rows, start = [], time.monotonic()
    keep = Path(args.out) / "executed" if args.keep else None
    for path, full in tqdm(runs, desc="notebooks", disable=args.quiet):
        row = measure(path, full, args.timeout, keep)
        if row is not None:
            rows.append(row)
            print(" ".join(f"{k}={v}" for k, v in row.items()), flush=True)
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    write_csv(out / "timing.csv", rows)
    write_run_txt(out, ["python", "-m", "tutorial.timing", *(argv or sys.argv[1:])],
                  f"wall time {time.monotonic() - start:.0f} s")  # fmt: skip
    return 0 if all(not r["stopped"] for r in rows) else 1


if __name__ == "__main__":
    sys.exit(main())
