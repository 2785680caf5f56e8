"""The policy zoo: every network the Push-T studies use, named once, trained once, cached.

    python -m minipusht zoo --jobs 2                 # train whatever is missing, all studies
    python -m minipusht zoo --study variants --list  # what one study needs, and what is cached

A zoo entry is (``TrainConfig``, dataset, seed). ``training.train`` keys its checkpoint
cache by exactly that, so a policy that two studies share (the P1 MIP, say, is the baseline
of the variants, loss, chunk and stabilise studies) is trained once; an interrupted
``prepare`` resumes where it stopped. Every entry keeps the P1 defaults except the one thing
its study varies. Each study names its entries (its ``needs``, ``minipusht/studies/``) from
the building blocks here.
"""

from __future__ import annotations

import tempfile
from dataclasses import dataclass, replace
from functools import lru_cache
from pathlib import Path

from minipusht.policies import training
from minipusht.policies.chunk import TrainConfig
from minipusht.policies.training import (
    DEFAULT_DATA,
    SHIPPED_DIR,
    find_checkpoint,
    read_state,
    train,
)
from toyexp.gcp import objectives
from toyexp.plumbing import cluster, files, records

CORE = ("regression", "flow", "mip")
QUALITY_DATA = {
    "deterministic": "deterministic_s0_n200",
    "multimodal": "multimodal_s0_n200",
    "noisy": "noisy_s0_n200",
    "delayed": "delayed_s0_n200",
}
# Section 4.2's ablation ladder beyond P1's five objectives: (objective, variant).
VARIANTS = (
    ("tsd", None),
    ("mip_nosup", "printed"),
    ("mip_nosup", "end_to_end"),
    ("mip_dagger", None),
    ("residual_regression", "appendix"),
    ("mip_obs", None),
    ("mip_dagger_obs", None),
)
P1_OBJECTIVES = ("regression", "flow", "mip", "straight_flow", "residual_regression")
SHIP_LIMIT_MB = 47  # all shipped checkpoints together
HORIZONS = (1, 8, 16, 32)


@dataclass(frozen=True)
class Entry:
    """One trained policy: its config, its demonstrations and its seed."""

    config: TrainConfig
    dataset: str = DEFAULT_DATA
    seed: int = 0

    @property
    def label(self) -> str:
        c = self.config
        name = c.objective + (f"[{c.variant}]" if c.variant else "")
        extras = [c.loss] if c.loss != "l2" else []
        if c.horizon != TrainConfig.horizon:
            extras.append(f"H={c.horizon}")
        if self.dataset != DEFAULT_DATA:
            extras.append(self.dataset)
        return name + (f" ({', '.join(extras)})" if extras else "") + f" seed {self.seed}"


def entry(objective: str, seed: int = 0, dataset: str = DEFAULT_DATA, **changes) -> Entry:
    """The P1-default policy of ``objective`` with ``changes`` to its ``TrainConfig``."""
    return Entry(replace(TrainConfig(objective=objective), **changes), dataset, seed)


@lru_cache(maxsize=64)
def _verified_sha256(name: str, version: tuple) -> str:
    from minipusht import data

    return data.load(name).sha256


def dataset_sha256(name: str) -> str:
    """``data.load(name).sha256``, loaded and verified once per process for each version of the
    file behind ``name`` (its path, size and modification time): a listing of many entries of
    one dataset checksums it once, and a dataset rewritten on disk is read again."""
    from minipusht import data

    path = data.resolve(name)
    if not path.exists():  # load says why
        return data.load(name).sha256
    stat = path.stat()
    return _verified_sha256(str(name), (str(path), stat.st_size, stat.st_mtime_ns))


def is_cached(e: Entry) -> bool:
    """Whether ``e`` has a readable checkpoint (a corrupt cached one counts as missing, so that
    ``prepare`` retrains it; a corrupt shipped one raises)."""
    return train_seconds(e) is not None


def trained(e: Entry) -> dict | None:
    """What ``e``'s checkpoint records of its training (None when it is not trained):
    ``train_seconds``, the wall time of its ``fit`` with as many jobs beside it as were running
    then, and ``machine``, ``toyexp.plumbing.records.machine()`` of the training process (None
    in checkpoints written before it was recorded)."""
    path = find_checkpoint(e.config, dataset_sha256(e.dataset), e.seed)
    if path is None:
        return None
    try:
        state = read_state(path)
        machine = state.get("machine")
        machine = records.with_kernel_isa(machine) if machine else machine
        return {"train_seconds": float(state["train_seconds"]), "machine": machine}
    except (ValueError, KeyError):  # unreadable: a cached one is retrained, a shipped one fails
        if path.parent.resolve() == SHIPPED_DIR.resolve():
            raise
        return None


def train_seconds(e: Entry) -> float | None:
    """``trained(e)``'s training time, None when ``e`` is not trained."""
    record = trained(e)
    return None if record is None else record["train_seconds"]


def load(e: Entry):
    """The trained ``ChunkPolicy`` of ``e`` (trains it first if it is not cached)."""
    return train(e.config, e.dataset, e.seed, progress=False)[0]


def _given(e: Entry) -> dict[str, bytes]:
    """The cached (not shipped) checkpoints that training ``e`` reads, as bytes: its teacher's
    (CTM, LMD distil a flow), so that a worker never retrains what the caller has."""
    name = objectives.declared(objectives.get(e.config.objective), "TEACHER")
    if name is None:
        return {}
    teacher = replace(e.config, objective=name, variant=None)
    path = find_checkpoint(teacher, dataset_sha256(e.dataset), e.seed)
    return {} if path is None or path.parent == SHIPPED_DIR else {path.name: path.read_bytes()}


def _train_one(
    task: tuple[Entry, bool, dict[str, bytes], int],
) -> tuple[str, float, dict[str, bytes]]:
    """Train one entry on ``threads`` torch threads into a fresh folder of this process,
    wherever it runs, and return (label, training time, every checkpoint it wrote as bytes: its
    own, and a teacher's it trained). The calling process's thread count is restored after."""
    import torch

    e, progress, given, threads = task
    previous = torch.get_num_threads()
    torch.set_num_threads(threads)  # the same numeric path in a worker and in this process
    try:
        with tempfile.TemporaryDirectory(prefix="zoo-") as folder:
            cluster.store(given, folder)
            _, meta = train(e.config, e.dataset, e.seed, progress=progress, cache_dir=Path(folder))
            made = {p.name: p.read_bytes() for p in sorted(Path(folder).glob("*.pt"))}
    finally:
        torch.set_num_threads(previous)
    return e.label, float(meta["train_seconds"]), {k: v for k, v in made.items() if k not in given}


def prepare(
    entries: list[Entry],
    jobs: int = 1,
    progress: bool = True,
    threads: int = 1,
    device: str = "cpu",
) -> None:
    """Train every entry that is not cached yet, ``jobs`` at a time, each on ``threads`` torch
    threads whether it trains in a worker or, alone, in this process (thread counts change
    float reductions, so one cache key gets one numeric path); on the executor of
    ``toyexp.plumbing.sweep.use`` when one is set, a dask cluster's say; on ``device`` (the config's
    ``device``, sent with each task; not part of the cache key).

    Each task returns its checkpoints' bytes and this process writes them into its own
    ``training.CACHE_DIR`` (atomically), so it works the same when the workers are other
    machines. A task that fails is reported (which one, why) after the others are stored, then
    ``cluster.TasksFailed``; a rerun trains only what is still missing."""
    missing = list(dict.fromkeys(e for e in entries if not is_cached(e)))
    if not missing:
        return
    print(f"training {len(missing)} policies ({jobs} at a time)", flush=True)
    tasks = [(replace(e, config=replace(e.config, device=device)), progress and jobs == 1,
              _given(e), threads) for e in missing]  # fmt: skip
    failures = []
    for _, out in cluster.each(
        _train_one, tasks, jobs, label=lambda t: t[0].label, desc="zoo", progress=progress
    ):
        if isinstance(out, cluster.Failure):
            print(f"  {out}", flush=True)
            failures.append(out)
            continue
        label, seconds, checkpoints = out
        cluster.store(checkpoints, training.CACHE_DIR)
        print(f"  trained {label} in {seconds:.0f} s", flush=True)
    cluster.raise_failures(failures, len(tasks), "policies", " (the others are cached), first")


def ship(entries: list[Entry]) -> list[Path]:
    """Copy the cached checkpoints of ``entries`` (float16 already) into ``minipusht/checkpoints/``
    so that ``load_policy`` and the studies find them in a fresh clone without training. Refuses
    (``ValueError``, nothing copied) when the shipped folder would pass ``SHIP_LIMIT_MB``."""
    from minipusht import data

    entries = list(dict.fromkeys(entries))
    sha = {name: data.load(name).sha256 for name in {e.dataset for e in entries}}  # once each
    paths = []
    for e in entries:
        path = find_checkpoint(e.config, sha[e.dataset], e.seed)
        if path is None:
            raise ValueError(f"{e.label} is not trained; run python -m minipusht zoo first")
        paths.append(path)
    new = [p for p in paths if p.parent != SHIPPED_DIR]
    shipped = sum(p.stat().st_size for p in SHIPPED_DIR.glob("*.pt"))
    total = (shipped + sum(p.stat().st_size for p in new)) / 1e6
    if total > SHIP_LIMIT_MB:
        raise ValueError(
            f"shipping would make {total:.1f} MB of checkpoints (limit {SHIP_LIMIT_MB})"
        )
    SHIPPED_DIR.mkdir(parents=True, exist_ok=True)
    for path in new:
        files.write_bytes(SHIPPED_DIR / path.name, path.read_bytes())
    return [SHIPPED_DIR / p.name for p in paths]
