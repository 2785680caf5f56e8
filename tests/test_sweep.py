"""``toyexp.plumbing.sweep.run``, the one job runner of every parallel command: same results
serially, in a process pool and on another executor; order kept unless asked; setup once per
process."""

import os
import threading
from concurrent.futures import ThreadPoolExecutor

import pytest

from toyexp.plumbing import sweep


def square(x: int) -> int:
    return x * x


def pid_and_square(x: int) -> tuple[int, int]:
    return os.getpid(), x * x


def thread_name(_: int) -> str:
    return threading.current_thread().name


class Setup:
    """Appends this process's id to a file: how often ``run`` called it, and where."""

    def __init__(self, path):
        self.path = str(path)

    def __call__(self) -> None:
        with open(self.path, "a") as f:
            f.write(f"{os.getpid()}\n")


def test_serial_and_pool_give_the_same_results_in_task_order(tmp_path):
    tasks = list(range(7))
    serial = list(sweep.run(square, tasks, jobs=1))
    assert serial == [x * x for x in tasks]
    setup = Setup(tmp_path / "setups.txt")
    pooled = list(sweep.run(pid_and_square, tasks, jobs=2, setup=setup))
    assert [value for _, value in pooled] == serial
    workers = {pid for pid, _ in pooled}
    assert os.getpid() not in workers  # the work ran in worker processes
    # One setup per worker process that ran a task, never one per task.
    setups = (tmp_path / "setups.txt").read_text().split()
    assert sorted(setups) == sorted(str(p) for p in workers)
    unordered = list(sweep.run(square, tasks, jobs=2, ordered=False))
    assert sorted(unordered) == serial


def test_serial_setup_runs_once(tmp_path):
    setup = Setup(tmp_path / "setups.txt")
    assert list(sweep.run(square, [1, 2, 3], setup=setup)) == [1, 4, 9]
    assert (tmp_path / "setups.txt").read_text().split() == [str(os.getpid())]


def test_any_executor_can_take_the_sweep():
    """``use`` hands every later sweep to another executor (a cluster's, here threads)."""
    with ThreadPoolExecutor(2, thread_name_prefix="elsewhere") as executor:
        sweep.use(executor)
        try:
            names = list(sweep.run(thread_name, range(4), jobs=1))
        finally:
            sweep.use(None)
    assert all(name.startswith("elsewhere") for name in names)
    assert list(sweep.run(thread_name, range(2))) == ["MainThread"] * 2


def test_a_failing_task_raises_in_the_caller():
    with pytest.raises(TypeError):
        list(sweep.run(square, [1, "x"], jobs=2))
