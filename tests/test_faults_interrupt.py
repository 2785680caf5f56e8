"""Ctrl-C and SIGTERM during a sweep (issue 36): every worker stops within seconds, the command
prints one line and exits 130 / 143, no partial file is left, and a rerun does only the work
that was missing. The sweep is ``tests/sweep_driver.py``, run in a subprocess."""

import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

DRIVER = Path(__file__).with_name("sweep_driver.py")
TASKS, SECONDS, JOBS = 6, 1.0, 2


def children(pid: int) -> set[tuple[int, str]]:
    """(pid, start time) of every live process whose parent is ``pid``, read from ``/proc``."""
    found = set()
    for entry in Path("/proc").iterdir():
        if not entry.name.isdigit():
            continue
        try:
            stat = (entry / "stat").read_text()
        except OSError:
            continue
        fields = stat.rsplit(")", 1)[1].split()  # after "(comm)": state, ppid, ...
        if int(fields[1]) == pid and fields[0] != "Z":
            found.add((int(entry.name), fields[19]))  # field 22 of stat: start time
    return found


def alive(process: tuple[int, str]) -> bool:
    """Whether ``process`` (pid, start time) still runs (not a zombie, not a reused pid)."""
    try:
        fields = Path(f"/proc/{process[0]}/stat").read_text().rsplit(")", 1)[1].split()
    except OSError:
        return False
    return fields[0] != "Z" and fields[19] == process[1]


def start(folder: Path) -> subprocess.Popen:
    env = os.environ | {"PYTHONPATH": str(DRIVER.parent.parent)}
    command = [sys.executable, str(DRIVER), str(folder), str(TASKS), str(SECONDS), str(JOBS)]
    return subprocess.Popen(command, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
                            env=env)  # fmt: skip


def markers(folder: Path) -> set[int]:
    return {int(p.stem) for p in folder.glob("*.done")}


@pytest.mark.parametrize("signum", [signal.SIGINT, signal.SIGTERM], ids=["SIGINT", "SIGTERM"])
def test_a_signal_stops_every_worker_and_a_rerun_resumes(tmp_path, signum):
    proc = start(tmp_path)
    seen: set[tuple[int, str]] = set()
    deadline = time.monotonic() + 60
    while len(markers(tmp_path)) < 2:  # interrupt once two tasks are done, two more running
        assert proc.poll() is None and time.monotonic() < deadline, proc.communicate()
        seen |= children(proc.pid)
        time.sleep(0.05)
    seen |= children(proc.pid)
    assert len(seen) >= JOBS  # the workers (and the resource tracker)
    os.kill(proc.pid, signum)
    stopped = time.monotonic()
    out, err = proc.communicate(timeout=15)
    assert proc.returncode == 128 + signum, err
    # One line, no traceback from the parent or a worker.
    done_before = markers(tmp_path)
    assert err.strip().splitlines() == [
        f"interrupted; {len(done_before)} of {TASKS} done, rerun the same command to resume"
    ]
    while any(alive(p) for p in seen) and time.monotonic() < stopped + 5:
        time.sleep(0.1)
    assert not [p for p in seen if alive(p)], "a process of the sweep outlived it"
    time.sleep(2 * SECONDS)  # an orphaned worker would finish its task meanwhile
    assert markers(tmp_path) == done_before
    assert sorted(p.name for p in tmp_path.iterdir() if p.name.endswith(".tmp")) == []
    assert len(done_before) < TASKS
    # The rerun starts exactly the tasks that were not done, and finishes them.
    rerun = start(tmp_path)
    out, err = rerun.communicate(timeout=60)
    assert rerun.returncode == 0, err
    started = {int(i) for i in out.splitlines()[0].split()[1:]}
    assert started == set(range(TASKS)) - done_before
    assert markers(tmp_path) == set(range(TASKS))


STOP_TWICE = """
import os, signal, sys, time
from multiprocessing import util
from toyexp.plumbing import sweep

def clean_up():  # a finalizer, like a semaphore's unlink-then-unregister
    os.kill(os.getpid(), signal.SIGTERM)  # the parent's second SIGTERM, mid-clean-up
    time.sleep(0.2)  # the handler would run here if it were not ignored
    print("clean-up finished", flush=True)

sweep._worker_init()
util.Finalize(None, clean_up, exitpriority=0)
os.kill(os.getpid(), signal.SIGTERM)
time.sleep(5)
print("not stopped", flush=True)
"""


def test_a_second_sigterm_does_not_cut_a_workers_clean_up_short():
    """The CI failure this guards against: SIGTERM re-entered ``_worker_stop`` between a
    semaphore's unlink and its unregister, and the resource tracker warned at exit."""
    env = os.environ | {"PYTHONPATH": str(DRIVER.parent.parent)}
    done = subprocess.run([sys.executable, "-c", STOP_TWICE], capture_output=True, text=True,
                          env=env, timeout=30)  # fmt: skip
    assert done.returncode == 128 + signal.SIGTERM, done.stderr
    assert done.stdout.splitlines() == ["clean-up finished"]


class FakeWorker:
    def __init__(self, pid: int):
        self.pid, self.signals = pid, 0

    def is_alive(self) -> bool:
        return True

    def terminate(self) -> None:
        self.signals += 1


def test_a_sweep_tells_each_worker_to_stop_once():
    """The signal handler, the sweep's clean-up and ``cli.guard`` each call ``terminate``."""
    from toyexp.plumbing import sweep

    workers = [FakeWorker(11), FakeWorker(12)]
    active = sweep._Sweep(total=4, processes=workers)
    for _ in range(3):
        active.terminate()
    assert [w.signals for w in workers] == [1, 1]
