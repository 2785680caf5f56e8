"""One way to run a sweep: ``run(fn, tasks, jobs)`` yields ``fn(task)`` for every task, in this
process, in a local process pool, or on any ``concurrent.futures.Executor``.

Every parallel command of the project (``python -m toyexp``, the Push-T zoo, the studies, the
recipe search, P1) goes through it. Its default is a pool of ``jobs`` spawned processes with one
torch thread each: these networks are small, and two cores are best used by two processes. A
user who outgrows one machine hands every sweep another executor once, without touching study
code::

    from dask.distributed import Client
    import toyexp.plumbing.sweep
    toyexp.plumbing.sweep.use(Client("scheduler:8786").get_executor())
    from minipusht.policies import zoo
    zoo.prepare(entries)            # now trained on the cluster's workers

``fn`` and the tasks must be picklable (module-level functions, dataclasses, tuples).

Interrupts: while a sweep runs, SIGINT (Ctrl-C) and SIGTERM raise ``Interrupted`` in this
process and stop its own workers at once (SIGTERM, then SIGKILL after ``GRACE`` seconds); a
worker ignores SIGINT (the terminal sends Ctrl-C to every process of the group: only this one
answers) and, told to stop, deletes the temporary file it was writing (``files.atomic``) and
exits. Results already done stay done: the commands that cache their work (the zoo, P1) resume
where they stopped. ``cli.guard`` turns ``Interrupted`` into one line and exit 130/143.

``cluster`` connects to a dask scheduler (``--scheduler``) and runs the sweeps whose
results are files (the zoo's checkpoints) so that those files come back to the caller.
"""

from __future__ import annotations

import multiprocessing
import multiprocessing.util
import os
import signal
import threading
import time
import uuid
from collections.abc import Callable, Iterable, Iterator
from concurrent.futures import Executor, Future, ProcessPoolExecutor, as_completed
from dataclasses import dataclass, field
from typing import Any

from toyexp.plumbing import files

_EXECUTOR: Executor | None = None  # set by ``use``: every sweep then runs there
_DONE: set[str] = set()  # the tokens of the runs whose setup this process has run
SIGNALS = (signal.SIGINT, signal.SIGTERM)
GRACE = 2.0  # seconds a stopped worker has to clean up before it is killed
_IN_WORKER = False  # True in a pool worker: its signals stay ``_worker_init``'s


class Interrupted(KeyboardInterrupt):
    """SIGINT or SIGTERM arrived (``signum``) with ``done`` of ``total`` tasks of the running
    sweep finished (both None outside a sweep). A ``KeyboardInterrupt``, so that ``except
    Exception`` blocks let it through."""

    def __init__(self, signum: int, done: int | None = None, total: int | None = None):
        super().__init__(signum, done, total)
        self.signum, self.done, self.total = int(signum), done, total

    def __str__(self) -> str:
        progress = "" if self.total is None else f" {self.done} of {self.total} done,"
        return f"interrupted;{progress} rerun the same command to resume"


@dataclass
class _Sweep:
    """A running ``run``: its tasks, what is done and (in a pool) the worker processes."""

    total: int
    futures: list[Future] = field(default_factory=list)
    processes: list = field(default_factory=list)
    finished: int = 0  # in this process: tasks returned
    told: set = field(default_factory=set)  # pids already sent SIGTERM

    def done(self) -> int:
        if not self.futures:
            return self.finished
        return sum(f.done() and not f.cancelled() and f.exception(0) is None for f in self.futures)

    def terminate(self) -> None:
        """Ask every worker of our own pool to stop (SIGTERM; the pool then fails the tasks
        left), or cancel the pending tasks of another executor; never blocks (signal-safe).

        Each worker is told once: the handler, the sweep's own clean-up and ``cli.guard`` all
        call this, and a second SIGTERM landing inside a worker's clean-up would cut it short
        (a semaphore unlinked but never unregistered: the resource tracker warns at exit)."""
        if not self.processes:
            for f in self.futures:
                f.cancel()
        for process in self.processes:
            if process.pid not in self.told and process.is_alive():
                self.told.add(process.pid)
                process.terminate()

    def stop(self) -> None:
        """End every worker: SIGTERM, ``GRACE`` seconds to clean up, then SIGKILL."""
        self.terminate()
        deadline = time.monotonic() + GRACE
        for process in self.processes:
            process.join(max(deadline - time.monotonic(), 0.0))
        for process in self.processes:
            if process.is_alive():
                process.kill()
                process.join(1.0)


_ACTIVE: list[_Sweep] = []  # the sweeps running in this process, innermost last


def on_signal(signum: int, frame: Any) -> None:
    """SIGINT/SIGTERM handler: ignore further signals, tell every running sweep's workers to
    stop, raise ``Interrupted`` with the innermost sweep's progress."""
    for s in SIGNALS:
        signal.signal(s, signal.SIG_IGN)
    for active in _ACTIVE:
        active.terminate()
    if _ACTIVE:
        raise Interrupted(signum, _ACTIVE[-1].done(), _ACTIVE[-1].total)
    raise Interrupted(signum)


def stop_all() -> None:
    """End the workers of every sweep still running (``cli.guard`` calls it on an interrupt,
    which may have arrived outside the sweep's own frame)."""
    for active in list(_ACTIVE):
        active.stop()


def _worker_stop(signum: int, frame: Any) -> None:
    """A worker told to stop: delete its partial file, release the semaphores it made (tqdm's
    lock, say: else the resource tracker warns about them at exit), exit at once (no
    traceback, no next task). Further SIGTERMs are ignored first: one arriving mid-clean-up
    would re-enter here and exit before the interrupted finalizer finished."""
    signal.signal(signal.SIGTERM, signal.SIG_IGN)
    files.remove_partial()
    multiprocessing.util._run_finalizers(0)  # what a normal exit runs; os._exit would not
    os._exit(128 + signum)


def _worker_init() -> None:
    """Every pool worker: Ctrl-C is the parent's to answer; SIGTERM ends it cleanly."""
    global _IN_WORKER
    _IN_WORKER = True
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    signal.signal(signal.SIGTERM, _worker_stop)


def use(executor: Executor | None) -> None:
    """Run every later sweep on ``executor`` (None: back to the local default)."""
    global _EXECUTOR
    _EXECUTOR = executor


def current() -> Executor | None:
    """The executor set by ``use`` (None: sweeps run here or in a local pool); on any other,
    tasks may run on machines that do not share this one's disk (``toyexp.plumbing.cluster``)."""
    return _EXECUTOR


@dataclass(frozen=True)
class _Call:
    """``fn(task)`` in a worker: one torch thread, and ``setup()`` once per process first."""

    fn: Callable[[Any], Any]
    setup: Callable[[], None] | None = None
    threads: int | None = 1
    token: str = ""  # one per ``run``: its setup runs once per process

    def __call__(self, task: Any) -> Any:
        if self.threads:
            import torch

            torch.set_num_threads(self.threads)
        if self.setup is not None and self.token not in _DONE:
            self.setup()
            _DONE.add(self.token)
        return self.fn(task)


class _Handlers:
    """``on_signal`` for SIGINT and SIGTERM while a sweep runs (main thread only), restored
    after; a no-op when they are already installed (``cli.guard``)."""

    def __enter__(self) -> _Handlers:
        self.saved = {}
        if threading.current_thread() is threading.main_thread() and not _IN_WORKER:
            self.saved = {s: signal.signal(s, on_signal) for s in SIGNALS}
        return self

    def __exit__(self, *exc: Any) -> None:
        for s, handler in self.saved.items():
            signal.signal(s, handler)


def run(
    fn: Callable[[Any], Any],
    tasks: Iterable[Any],
    jobs: int = 1,
    *,
    ordered: bool = True,
    setup: Callable[[], None] | None = None,
    executor: Executor | None = None,
    threads: int | None = 1,
) -> Iterator[Any]:
    """Yield ``fn(task)`` for every task: in task order (``ordered``) or as each completes.

    Where: on ``executor`` if given, else on the one set by ``use``, else (``jobs > 1``) in a
    pool of ``jobs`` spawned processes, else in this process (torch threads left as they are).
    ``setup`` runs once in every process before its first task (e.g. a warm-up that keeps
    one-time costs out of timed work). ``threads``: torch threads in every worker (None: torch
    is left alone, not even imported, for work that does not use it). SIGINT or SIGTERM
    meanwhile raise ``Interrupted`` (done and total counts of this sweep) after ending this
    sweep's own workers.
    """
    tasks = list(tasks)
    token = uuid.uuid4().hex
    executor = executor or _EXECUTOR
    active = _Sweep(len(tasks))
    _ACTIVE.append(active)
    try:
        with _Handlers():
            if executor is None and (jobs <= 1 or len(tasks) <= 1):
                call = _Call(fn, setup, threads=None, token=token)
                for task in tasks:
                    result = call(task)
                    active.finished += 1
                    yield result
                return
            own = executor is None
            if own:
                context = multiprocessing.get_context("spawn")
                executor = ProcessPoolExecutor(jobs, mp_context=context, initializer=_worker_init)
            try:
                call = _Call(fn, setup, threads=threads, token=token)
                active.futures = [executor.submit(call, task) for task in tasks]
                if own:  # the pool starts its workers as tasks arrive: all started by now
                    active.processes = list(getattr(executor, "_processes", {}).values())
                futures = active.futures
                for future in futures if ordered else as_completed(futures):
                    yield future.result()
            except BaseException:  # an interrupt, a failed task, or the caller gave up
                if own:
                    active.stop()  # never wait for running tasks
                    executor.shutdown(wait=False, cancel_futures=True)
                raise
            if own:
                executor.shutdown(cancel_futures=True)
    except KeyboardInterrupt as error:  # Ctrl-C without our handler (another thread's sweep)
        if isinstance(error, Interrupted) and error.total is not None:
            raise
        signum = getattr(error, "signum", signal.SIGINT)
        raise Interrupted(signum, active.done(), active.total) from None
    finally:
        _ACTIVE.remove(active)
