"""A tiny resumable sweep for ``tests/test_faults_interrupt.py``: task ``i`` sleeps inside an
atomic write of ``<folder>/<i>.done`` (so that a kill mid-task would leave a temporary file),
tasks whose marker exists are skipped, like the zoo's cached checkpoints.

    python tests/sweep_driver.py FOLDER TASKS SECONDS JOBS

Prints ``running 3 4 5`` (the tasks it starts) and, at the end, ``finished``.
"""

import os
import sys
import time
from pathlib import Path

from tqdm.auto import tqdm

from toyexp.plumbing import cli, files, sweep


def mark(task: tuple[str, int, float]) -> int:
    """Task ``i``: log its start, then write ``i.done`` slowly (``seconds`` inside the write)."""
    folder, i, seconds = task
    tqdm.get_lock()  # a semaphore of the worker's own, as a progress bar makes one
    with open(os.path.join(folder, "started.log"), "a") as log:
        log.write(f"{i}\n")
    with files.atomic(Path(folder) / f"{i}.done") as f:
        f.write(f"task {i}\n")
        time.sleep(seconds)
    return i


def main(argv: list[str]) -> None:
    folder, n, seconds, jobs = argv[0], int(argv[1]), float(argv[2]), int(argv[3])
    todo = [i for i in range(n) if not (Path(folder) / f"{i}.done").exists()]
    print("running", *todo, flush=True)
    tasks = [(folder, i, seconds) for i in todo]
    for _ in sweep.run(mark, tasks, jobs, ordered=False, threads=None):
        pass
    print("finished", flush=True)


if __name__ == "__main__":
    cli.guard(main, sys.argv[1:])
