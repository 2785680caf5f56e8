"""Sweeps on a dask.distributed cluster, whose workers need not share the caller's disk.

    python -m minipusht zoo --scheduler tcp://10.0.0.5:8786
    python -m toyexp --task lie --scheduler tcp://10.0.0.5:8786

``connect(address)`` hands every later ``toyexp.plumbing.sweep.run`` to the scheduler's workers
(``sweep.use(Client(address).get_executor())``, what ``--scheduler`` does). ``each`` runs a
sweep whose tasks *return* what they made (the zoo's checkpoints as bytes, result rows): one
tqdm bar in the caller advances as tasks finish wherever they run, and a task that raises, or
whose worker dies, comes back as a ``Failure`` naming it and why while the others' results still
arrive. The caller then stores what came back with ``store`` (atomically), so nothing a worker
leaves on its own disk is needed afterwards.

dask.distributed is an optional extra: ``pip install -e .[cluster]``.
"""

from __future__ import annotations

import argparse
import sys
import uuid
from collections.abc import Callable, Iterable, Iterator
from concurrent.futures import Executor, as_completed
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from tqdm.auto import tqdm

from toyexp.plumbing import files, sweep

TIMEOUT = 10.0  # seconds to wait for a scheduler to answer


class ClusterError(RuntimeError):
    """Why ``--scheduler`` cannot be used, in one line (dask missing, no scheduler there)."""


class TasksFailed(RuntimeError):
    """Some tasks of a sweep failed after the others' results were kept: how many, and the
    first one's ``Failure`` (which task, why), in one line."""


def raise_failures(failures: list, total: int, what: str, note: str = "") -> None:
    """``TasksFailed`` naming how many of ``total`` ``what`` failed (then ``note``) and the first
    ``Failure``; nothing when ``failures`` is empty."""
    if failures:
        raise TasksFailed(f"{len(failures)} of {total} {what} failed{note}: {failures[0]}")


def connect(address: str, timeout: float | None = None) -> Executor:
    """Run every later sweep on the workers of the dask scheduler at ``address`` (its
    executor is returned); ``ClusterError`` when dask is not installed or nobody answers."""
    try:
        from dask.distributed import Client
    except ImportError:
        raise ClusterError(
            "--scheduler needs dask.distributed: pip install -e .[cluster]"
        ) from None
    try:
        client = Client(address, timeout=TIMEOUT if timeout is None else timeout)
    except (OSError, TimeoutError, ValueError) as error:
        raise ClusterError(f"no dask scheduler at {address}: {_why(error)}") from None
    executor = client.get_executor()
    sweep.use(executor)
    return executor


def add_scheduler_option(parser: argparse.ArgumentParser) -> None:
    """``--scheduler ADDRESS``, shared by ``python -m toyexp`` and the minipusht commands."""
    parser.add_argument(
        "--scheduler",
        default=None,
        metavar="ADDRESS",
        help="run the sweep on the workers of this dask scheduler (tcp://host:8786; needs "
        "pip install -e .[cluster]); checkpoints and results come back to this process",
    )


def use_scheduler(address: str | None, prog: str) -> None:
    """``connect(address)`` when one is given; a one-line error naming ``prog`` and exit 2 when
    that fails."""
    if address:
        try:
            connect(address)
        except ClusterError as error:
            print(f"{prog}: error: {error}", file=sys.stderr)
            raise SystemExit(2) from None


def store(blobs: dict[str, bytes], folder: str | Path) -> list[Path]:
    """Write every ``name: bytes`` of ``blobs`` into ``folder``, each atomically
    (``toyexp.plumbing.files.write_bytes``)."""
    paths = [Path(folder) / name for name in blobs]
    for path, blob in zip(paths, blobs.values(), strict=True):
        files.write_bytes(path, blob)
    return paths


@dataclass(frozen=True)
class Failure:
    """A task that returned nothing: its position in the sweep, its label and why."""

    index: int
    label: str
    error: str

    def __str__(self) -> str:
        return f"task {self.index} ({self.label}) failed: {self.error}"


@dataclass(frozen=True)
class _Raised:
    """What a worker returns instead of raising: the exception in one line."""

    why: str


@dataclass(frozen=True)
class _Guarded:
    """``(index, fn(task))`` in a worker, or ``(index, _Raised(why))`` if ``fn`` raised: one
    failing task then does not end the sweep, and the caller learns which one it was."""

    fn: Callable[[Any], Any]

    def __call__(self, item: tuple[int, Any]) -> tuple[int, Any]:
        index, task = item
        try:
            return index, self.fn(task)
        except Exception as error:
            return index, _Raised(_why(error))


def _why(error: BaseException) -> str:
    lines = str(error).strip().splitlines()
    return f"{type(error).__name__}: {lines[0]}" if lines else type(error).__name__


def each(
    fn: Callable[[Any], Any],
    tasks: Iterable[Any],
    jobs: int = 1,
    *,
    label: Callable[[Any], str] = str,
    desc: str = "sweep",
    progress: bool = True,
) -> Iterator[tuple[int, Any]]:
    """Yield ``(index, fn(task))`` for every task as it completes, or ``(index, Failure)`` for
    one that raised or whose worker died (``label(task)`` names it), with one progress bar.

    Where: like ``sweep.run`` (here, a local pool of ``jobs``, or the executor of
    ``sweep.use``). On another executor the futures are awaited here one by one, so a lost
    worker (dask's ``KilledWorker``) costs only the tasks it was running.
    """
    tasks = list(tasks)
    items = list(enumerate(tasks))
    bar = tqdm(total=len(items), desc=desc, unit="task", disable=not progress)
    try:
        for index, out in _outcomes(_Guarded(fn), items, jobs):
            if isinstance(out, _Raised):
                out = Failure(index, label(tasks[index]), out.why)
            bar.update()
            yield index, out
    finally:
        bar.close()


def _outcomes(call: _Guarded, items: list, jobs: int) -> Iterator[tuple[int, Any]]:
    executor = sweep.current()
    if executor is None:
        yield from sweep.run(call, items, jobs, ordered=False)
        return
    # A fresh token per sweep gives every task a new key: dask would otherwise hand a rerun
    # the remembered outcome of an identical task (a KilledWorker, say).
    task = sweep._Call(call, token=uuid.uuid4().hex)
    futures = {executor.submit(task, item): item[0] for item in items}
    try:
        for future in as_completed(futures):
            try:
                yield future.result()
            except Exception as error:  # the task never returned: its worker died, say
                yield futures[future], _Raised(_why(error))
    finally:
        for future in futures:
            future.cancel()
