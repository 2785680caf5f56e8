"""Train chunked policies on Push-T demonstrations, through a checkpoint cache.

    policy, info = train(TrainConfig(objective="mip"), "deterministic_s0_n1000", seed=0)
    policy = load_policy("mip", seed=0)    # shipped or cached, never trained here

Checkpoints are keyed by a hash of (TrainConfig, dataset checksum, seed, network layout):
``train`` loads a shipped one from ``minipusht/checkpoints/`` or a cached one from
``.cache/minipusht/`` when it exists and trains (then caches) otherwise, so later studies
reuse networks instead of retraining. A loaded policy runs the weights as stored (float16,
see ``ChunkPolicy.state``); ``evaluation.evaluate`` runs it in closed loop.
"""

from __future__ import annotations

import hashlib
import io
import json
import os
import time
import warnings
from collections.abc import Callable
from dataclasses import MISSING, fields, replace
from pathlib import Path

import numpy as np
import torch

from minipusht import data
from minipusht.policies.chunk import (
    FEATURE_DIMS,
    ChunkPolicy,
    Normaliser,
    TrainConfig,
    make_samples,
)
from toyexp.gcp import objectives
from toyexp.gcp.train import fit, training_device
from toyexp.gcp.train import flop_per_step as count_step_flop
from toyexp.plumbing import files, records

ROOT = Path(__file__).resolve().parent.parent
SHIPPED_DIR = ROOT / "checkpoints"
CACHE_VARIABLE = "MINIPUSHT_CACHE_DIR"  # where this process caches checkpoints, when set
CACHE_DIR = Path(os.environ.get(CACHE_VARIABLE) or ROOT.parent / ".cache" / "minipusht")
DEFAULT_DATA = "deterministic_s0_n1000"


def net_layout(config: TrainConfig) -> list[list]:
    """Name and shape of every parameter of the network ``config`` builds.

    Part of the cache key, so that a change to ``toyexp.gcp.nets`` (a new input layer, say) makes
    old checkpoints miss the cache instead of failing to load into the new architecture.
    """
    net = ChunkPolicy.build_net(config)
    return [[name, list(p.shape)] for name, p in net.state_dict().items()]


def cache_key(config: TrainConfig, dataset_sha256: str, seed: int) -> str:
    """16 hex digits identifying a training run: its config without the fields that are at the
    value runs had before they existed (``TrainConfig.unkeyed``: adding a field with a default
    changes no key) or that do not change what is trained (``device``), the data, the seed and
    the network's layout."""
    values = {}
    for f in fields(config):
        value, unkeyed = getattr(config, f.name), type(config).unkeyed(f)
        if f.metadata.get("key", True) and not (unkeyed is not MISSING and value == unkeyed):
            values[f.name] = value
    blob = json.dumps(
        {
            "config": values,
            "data": dataset_sha256,
            "seed": seed,
            "net": net_layout(config),
        },
        sort_keys=True,
    )
    return hashlib.sha256(blob.encode()).hexdigest()[:16]


def checkpoint_name(config: TrainConfig, key: str) -> str:
    variant = f"-{config.variant}" if config.variant else ""
    return f"{config.objective}{variant}-{config.loss}-{key}.pt"


def find_checkpoint(
    config: TrainConfig, dataset_sha256: str, seed: int, cache_dir: Path | None = None
) -> Path | None:
    """The shipped checkpoint of the run, else the one in ``cache_dir`` (default ``CACHE_DIR``)."""
    name = checkpoint_name(config, cache_key(config, dataset_sha256, seed))
    for folder in (SHIPPED_DIR, CACHE_DIR if cache_dir is None else Path(cache_dir)):
        if (folder / name).exists():
            return folder / name
    return None


def checkpoint_fix(path: str | Path) -> str:
    """What to do about an unreadable checkpoint: a shipped one is restored from git, a cached
    one deleted (the next ``train`` of its config retrains it)."""
    path = Path(path)
    if path.parent.resolve() == SHIPPED_DIR.resolve():
        return f"restore the shipped file with `git checkout -- {path}`"
    return "delete it and rerun the command that trained it (or `python -m minipusht train`)"


def read_state(path: str | Path, blob: bytes | None = None) -> dict:
    """The dict stored in the checkpoint file ``path`` (or in ``blob``, that file's bytes sent
    from another machine); ``files.UnreadableFile`` (one line: the file, what is wrong,
    ``checkpoint_fix``) when it is empty, truncated or not a checkpoint."""
    path = Path(path)
    if blob is None and not path.is_file():
        raise FileNotFoundError(f"no checkpoint file {str(path)!r}")
    if (path.stat().st_size if blob is None else len(blob)) == 0:
        raise files.UnreadableFile(path, "empty checkpoint file", checkpoint_fix(path))
    try:
        source = path if blob is None else io.BytesIO(blob)
        state = torch.load(source, map_location="cpu", weights_only=True)
    except Exception as error:  # truncated zip, pickle errors, a foreign format
        reason = " ".join(str(error).split())[:160] or type(error).__name__
        raise files.UnreadableFile(
            path,
            f"unreadable checkpoint, truncated or not a torch file ({type(error).__name__}: "
            f"{reason})",
            checkpoint_fix(path),
        ) from None
    if not isinstance(state, dict) or not {"config", "weights"} <= set(state):
        raise files.UnreadableFile(
            path, "not a minipusht checkpoint (no config and weights)", checkpoint_fix(path)
        )
    return state


def load_checkpoint(path: str | Path, blob: bytes | None = None) -> tuple[ChunkPolicy, dict]:
    """(policy, the checkpoint's metadata: seed, dataset, train_seconds, loss history...), from
    the file ``path`` or from ``blob``, its bytes (``read_state``).

    Raises ``files.UnreadableFile`` (a ``ValueError``, one line naming the file and the fix)
    for a file that is empty, truncated, not a checkpoint or of a layout this code cannot load.
    """
    state = read_state(path, blob)
    meta = {k: v for k, v in state.items() if k not in ("weights",)}
    try:
        policy = ChunkPolicy.from_state(state)
    except Exception as error:  # another version's layout: missing keys, other shapes
        reason = " ".join(str(error).split())[:160] or type(error).__name__
        raise files.UnreadableFile(
            path,
            f"checkpoint of another layout or version ({type(error).__name__}: {reason})",
            checkpoint_fix(path),
        ) from None
    return policy, meta


def load_policy(
    objective: str, seed: int = 0, *, dataset: str = DEFAULT_DATA, **config_overrides
) -> ChunkPolicy:
    """The shipped (or cached) policy of ``TrainConfig(objective=..., **config_overrides)``
    trained on ``dataset`` from ``seed``, without training.

    Raises ``FileNotFoundError`` naming the command that trains it when there is none, and
    ``TypeError`` for an override that is not a ``TrainConfig`` field.
    """
    names = list(TrainConfig.__dataclass_fields__)
    unknown = sorted(set(config_overrides) - set(names))
    if unknown:
        raise TypeError(f"unknown TrainConfig field {unknown[0]!r}; valid: {', '.join(names)}")
    config = TrainConfig(objective=objective, **config_overrides)
    path = find_checkpoint(config, data.load(dataset).sha256, seed)
    if path is None:
        flags = "".join(f" --{k.replace('_', '-')} {v}" for k, v in config_overrides.items())
        raise FileNotFoundError(
            f"no trained {objective} policy for seed {seed} on {dataset} with "
            f"{config_overrides or 'the default config'}; train it with: python -m minipusht "
            f"train --objective {objective} --seed {seed} --data {dataset}{flags}"
        )
    return load_checkpoint(path)[0]


def training_data(
    config: TrainConfig, ds: data.Dataset
) -> tuple[tuple[torch.Tensor, torch.Tensor], tuple[Normaliser, Normaliser]]:
    """What ``train`` hands ``fit``: the demonstrations of ``ds`` as chunked samples
    (``make_samples``), each side scaled to [-1, 1] by a ``Normaliser`` fitted on them.

    Returns ``((obs (N, n_obs * D), act (N, horizon, 2)), (obs_norm, act_norm))``: float32
    tensors, and the two normalisers a ``ChunkPolicy`` needs to read the network out.
    """
    obs, act = make_samples(ds.episodes(config.labels), config)
    obs_norm, act_norm = Normaliser.fit(obs), Normaliser.fit(act)
    obs_t = torch.as_tensor(obs_norm.encode(obs).reshape(len(obs), -1), dtype=torch.float32)
    act_t = torch.as_tensor(act_norm.encode(act), dtype=torch.float32)
    return (obs_t, act_t), (obs_norm, act_norm)


def train(
    config: TrainConfig,
    dataset: str = DEFAULT_DATA,
    seed: int = 0,
    *,
    progress: bool = True,
    retrain: bool = False,
    curve: Callable[[ChunkPolicy, dict], dict] | None = None,
    curve_points: int = 0,
    cache_dir: Path | None = None,
) -> tuple[ChunkPolicy, dict]:
    """A policy trained with ``config`` on ``dataset`` (name or path) from ``seed``.

    Loads the matching checkpoint when there is one (unless ``retrain``); otherwise trains with
    ``toyexp.gcp.train.fit`` (``torch.manual_seed(seed)`` for the initialisation, ``seed`` for the
    batches and noise), writes the checkpoint to ``.cache/minipusht/`` and reloads it.
    With ``curve``, training pauses at ``curve_points`` evenly spaced steps (the last one
    included) and ``curve(policy, point)`` measures the weights so far (EMA ones under EMA, as
    float16 like a checkpoint); ``point`` holds ``step`` and ``train_seconds`` (training time to
    that point, measurements excluded). The point with the dict it returns is stored in the
    checkpoint as ``curve``.
    An objective that distils a trained network (``TEACHER``: CTM and LMD distil a flow) gets
    the ``train`` of the same config with the teacher's objective, same data and seed (the
    shipped P1 flow for the default config), frozen; its ``train_seconds`` is end to end, the
    teacher's training time (also stored as ``teacher_seconds``) plus its own.
    ``config.device`` is where the network trains (and its teacher); the checkpoint and the
    returned policy are on the CPU, as are evaluation and inference.
    ``cache_dir`` (default ``CACHE_DIR``) is the cache folder read and written, the teacher's
    included: a sweep's worker trains into a fresh one and hands the files back to the caller
    (``minipusht.policies.zoo.prepare``).
    Returns (policy, metadata) where metadata has ``path``, ``train_seconds``, ``loss_history``,
    ``machine`` (``toyexp.plumbing.records.machine()`` of the training process; absent in
    checkpoints written before it was recorded) and ``curve`` when measured.
    """
    ds = data.load(dataset)
    existing = None if retrain else find_checkpoint(config, ds.sha256, seed, cache_dir)
    if existing is not None:
        try:
            policy, meta = load_checkpoint(existing)
        except files.UnreadableFile as error:  # a truncated or foreign file: say so, retrain
            if existing.parent.resolve() == SHIPPED_DIR.resolve():
                raise  # a shipped checkpoint is part of the repository: never silently replaced
            warnings.warn(f"unreadable checkpoint ({error}); retraining", stacklevel=2)
        else:
            meta["path"] = str(existing)
            return policy, meta

    def train_teacher(name: str) -> tuple[torch.nn.Module, float]:  # through the checkpoint cache
        teacher, meta = train(replace(config, objective=name, variant=None), dataset, seed,
                              progress=progress, cache_dir=cache_dir)  # fmt: skip
        return teacher.net, meta["train_seconds"]

    # CTM and LMD distil this seed's flow, trained (or loaded) first
    teacher_kwargs, teacher_seconds = objectives.teacher_kwargs(config.objective, train_teacher)
    training_device(config.device)  # ValueError before any work when it is not available here
    (obs_t, act_t), (obs_norm, act_norm) = training_data(config, ds)
    torch.manual_seed(seed)
    net = ChunkPolicy.build_net(config)
    points, paused = [], 0.0
    start = time.perf_counter()

    def measure(step: int, model: torch.nn.Module) -> None:
        nonlocal paused
        pause = time.perf_counter()
        state = ChunkPolicy(config, model, obs_norm, act_norm).state()
        state["weights"] = {k: v.cpu() for k, v in state["weights"].items()}
        snapshot = ChunkPolicy.from_state(state)
        row = {"step": step, "train_seconds": round(pause - start - paused, 1)}
        points.append(row | curve(snapshot, row))
        paused += time.perf_counter() - pause

    history = fit(
        config.objective,
        net,
        (obs_t, act_t),
        config.optim(),
        seed=seed,
        progress=progress,
        norm=config.loss,
        callback=measure if curve is not None else None,
        callback_every=max(config.steps // curve_points, 1) if curve_points else 0,
        **config.loss_kwargs(),
        **teacher_kwargs,
    )
    seconds = time.perf_counter() - start - paused + teacher_seconds
    policy = ChunkPolicy(config, net.cpu(), obs_norm, act_norm)
    key = cache_key(config, ds.sha256, seed)
    path = (CACHE_DIR if cache_dir is None else Path(cache_dir)) / checkpoint_name(config, key)
    path.parent.mkdir(parents=True, exist_ok=True)
    every = max(config.steps // 200, 1)  # keep 200 points of the loss curve
    state = policy.state(
        seed=seed,
        dataset=str(ds.meta.get("style")),
        dataset_sha256=ds.sha256,
        key=key,
        train_seconds=seconds,
        **({"teacher_seconds": teacher_seconds} if teacher_kwargs else {}),
        loss_history=[
            float(np.mean(history[i : i + every])) for i in range(0, len(history), every)
        ],
        n_samples=len(obs_t),
        machine=records.machine(),  # CPU, kernel path, threads, versions: what it trained on
        **({"curve": points} if curve is not None else {}),
    )
    with files.atomic(path, "wb") as f:  # written whole, then renamed: never half a checkpoint
        torch.save(state, f)
    policy, meta = load_checkpoint(path)
    meta["path"] = str(path)
    return policy, meta


def flop_per_step(config: TrainConfig) -> int:
    """FLOP of one training step (loss, backward) of ``config``'s objective and network on one
    batch of random data (``toyexp.gcp.train.flop_per_step``: matmuls and convolutions; the
    optimiser's and the elementwise work are left out, a few per cent here)."""
    net = ChunkPolicy.build_net(config)
    gen = torch.Generator().manual_seed(0)
    obs = torch.randn(config.batch_size, config.n_obs * FEATURE_DIMS[config.obs], generator=gen)
    act = torch.randn(config.batch_size, config.horizon, 2, generator=gen)
    objective, extra = objectives.get(config.objective), {}
    if objectives.declared(objective, "TEACHER") is not None:  # its forward passes count
        teacher = ChunkPolicy.build_net(replace(config, objective=objective.TEACHER, variant=None))
        extra = {"teacher": teacher.requires_grad_(False)}
    return count_step_flop(
        objective, net, obs, act, norm=config.loss, **config.loss_kwargs(), **extra
    )
