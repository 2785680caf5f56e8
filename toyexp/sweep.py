"""One way to run a sweep: ``run(fn, tasks, jobs)`` yields ``fn(task)`` for every task, in this
process, in a local process pool, or on any ``concurrent.futures.Executor``.

Every parallel command of the project (``python -m toyexp``, the Push-T zoo, the studies, the
recipe search, P1) goes through it. Its default is a pool of ``jobs`` spawned processes with one
torch thread each: these networks are small, and two cores are best used by two processes. A
user who outgrows one machine hands every sweep another executor once, without touching study
code::

    from dask.distributed import Client
    import toyexp.sweep
    toyexp.sweep.use(Client("scheduler:8786").get_executor())
    from minipusht.policies import zoo
    zoo.prepare(entries)            # now trained on the cluster's workers

``fn`` and the tasks must be picklable (module-level functions, dataclasses, tuples).
``toyexp.cluster`` connects to a dask scheduler (``--scheduler``) and runs the sweeps whose
results are files (the zoo's checkpoints) so that those files come back to the caller.
"""

from __future__ import annotations

import multiprocessing
import uuid
from collections.abc import Callable, Iterable, Iterator
from concurrent.futures import Executor, ProcessPoolExecutor, as_completed
from dataclasses import dataclass
from typing import Any

_EXECUTOR: Executor | None = None  # set by ``use``: every sweep then runs there
_DONE: set[str] = set()  # the tokens of the runs whose setup this process has run


def use(executor: Executor | None) -> None:
    """Run every later sweep on ``executor`` (None: back to the local default)."""
    global _EXECUTOR
    _EXECUTOR = executor


def current() -> Executor | None:
    """The executor set by ``use`` (None: sweeps run here or in a local pool); on any other,
    tasks may run on machines that do not share this one's disk (``toyexp.cluster``)."""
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


def run(
    fn: Callable[[Any], Any],
    tasks: Iterable[Any],
    jobs: int = 1,
    *,
    ordered: bool = True,
    setup: Callable[[], None] | None = None,
    executor: Executor | None = None,
) -> Iterator[Any]:
    """Yield ``fn(task)`` for every task: in task order (``ordered``) or as each completes.

    Where: on ``executor`` if given, else on the one set by ``use``, else (``jobs > 1``) in a
    pool of ``jobs`` spawned processes, else in this process (torch threads left as they are).
    ``setup`` runs once in every process before its first task (e.g. a warm-up that keeps
    one-time costs out of timed work).
    """
    tasks = list(tasks)
    token = uuid.uuid4().hex
    executor = executor or _EXECUTOR
    if executor is None and (jobs <= 1 or len(tasks) <= 1):
        call = _Call(fn, setup, threads=None, token=token)
        yield from (call(task) for task in tasks)
        return
    own = executor is None
    if own:
        executor = ProcessPoolExecutor(jobs, mp_context=multiprocessing.get_context("spawn"))
    try:
        call = _Call(fn, setup, token=token)
        futures = [executor.submit(call, task) for task in tasks]
        for future in futures if ordered else as_completed(futures):
            yield future.result()
    finally:
        if own:
            executor.shutdown(cancel_futures=True)
