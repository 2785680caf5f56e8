"""Train chunked policies (cached) and evaluate them in closed loop on Push-T.

    policy, info = train(TrainConfig(objective="mip"), "deterministic_s0_n1000", seed=0)
    result = evaluate(policy, episodes=100, seed=0)   # success rate, mean max score

Checkpoints are keyed by a hash of (TrainConfig, dataset checksum, seed, network layout):
``train`` loads a shipped one from ``minipusht/checkpoints/`` or a cached one from
``.cache/minipusht/`` when it exists and trains (then caches) otherwise, so later studies
reuse networks instead of retraining. Evaluation always runs the weights as stored (float16,
see ``ChunkPolicy.state``).
"""

from __future__ import annotations

import hashlib
import json
import time
from collections.abc import Callable
from dataclasses import asdict
from pathlib import Path

import gymnasium as gym
import numpy as np
import torch
from tqdm.auto import tqdm

from minipusht import ENV_ID, data
from minipusht.env import WORKSPACE, reset_state_of
from minipusht.policy import (
    ADDED_FIELDS,
    ChunkPolicy,
    Normaliser,
    TrainConfig,
    demo_steps,
    make_samples,
)
from toyexp.train import fit

ROOT = Path(__file__).resolve().parent
SHIPPED_DIR = ROOT / "checkpoints"
CACHE_DIR = ROOT.parent / ".cache" / "minipusht"
DEFAULT_DATA = "deterministic_s0_n1000"


def net_layout(config: TrainConfig) -> list[list]:
    """Name and shape of every parameter of the network ``config`` builds.

    Part of the cache key, so that a change to ``toyexp.nets`` (a new input layer, say) makes
    old checkpoints miss the cache instead of failing to load into the new architecture.
    """
    net = ChunkPolicy.build_net(config)
    return [[name, list(p.shape)] for name, p in net.state_dict().items()]


def cache_key(config: TrainConfig, dataset_sha256: str, seed: int) -> str:
    """16 hex digits identifying a training run."""
    values = asdict(config)
    for name, implicit in ADDED_FIELDS.items():  # keeps older checkpoints' keys valid
        if values[name] == implicit:
            del values[name]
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


def find_checkpoint(config: TrainConfig, dataset_sha256: str, seed: int) -> Path | None:
    name = checkpoint_name(config, cache_key(config, dataset_sha256, seed))
    for folder in (SHIPPED_DIR, CACHE_DIR):
        if (folder / name).exists():
            return folder / name
    return None


def load_checkpoint(path: str | Path) -> tuple[ChunkPolicy, dict]:
    """(policy, the checkpoint's metadata: seed, dataset, train_seconds, loss history...)."""
    state = torch.load(path, map_location="cpu", weights_only=True)
    meta = {k: v for k, v in state.items() if k not in ("weights",)}
    return ChunkPolicy.from_state(state), meta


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


def train(
    config: TrainConfig,
    dataset: str = DEFAULT_DATA,
    seed: int = 0,
    *,
    progress: bool = True,
    retrain: bool = False,
    curve: Callable[[ChunkPolicy, dict], dict] | None = None,
    curve_points: int = 0,
) -> tuple[ChunkPolicy, dict]:
    """A policy trained with ``config`` on ``dataset`` (name or path) from ``seed``.

    Loads the matching checkpoint when there is one (unless ``retrain``); otherwise trains with
    ``toyexp.train.fit`` (``torch.manual_seed(seed)`` for the initialisation, ``seed`` for the
    batches and noise), writes the checkpoint to ``.cache/minipusht/`` and reloads it.
    With ``curve``, training pauses at ``curve_points`` evenly spaced steps (the last one
    included) and ``curve(policy, point)`` measures the weights so far (EMA ones under EMA, as
    float16 like a checkpoint); ``point`` holds ``step`` and ``train_seconds`` (training time to
    that point, measurements excluded). The point with the dict it returns is stored in the
    checkpoint as ``curve``.
    Returns (policy, metadata) where metadata has ``path``, ``train_seconds``, ``loss_history``
    (and ``curve`` when measured).
    """
    ds = data.load(dataset)
    existing = None if retrain else find_checkpoint(config, ds.sha256, seed)
    if existing is not None:
        policy, meta = load_checkpoint(existing)
        meta["path"] = str(existing)
        return policy, meta
    obs, act = make_samples(ds.episodes(config.labels), config)
    obs_norm, act_norm = Normaliser.fit(obs), Normaliser.fit(act)
    obs_t = torch.as_tensor(obs_norm.encode(obs).reshape(len(obs), -1), dtype=torch.float32)
    act_t = torch.as_tensor(act_norm.encode(act), dtype=torch.float32)
    torch.manual_seed(seed)
    net = ChunkPolicy.build_net(config)
    points, paused = [], 0.0
    start = time.perf_counter()

    def measure(step: int, model: torch.nn.Module) -> None:
        nonlocal paused
        pause = time.perf_counter()
        snapshot = ChunkPolicy.from_state(ChunkPolicy(config, model, obs_norm, act_norm).state())
        row = {"step": step, "train_seconds": round(pause - start - paused, 1)}
        points.append(row | curve(snapshot, row))
        paused += time.perf_counter() - pause

    history = fit(
        config.objective,
        net,
        obs_t,
        act_t,
        seed=seed,
        progress=progress,
        norm=config.loss,
        callback=measure if curve is not None else None,
        callback_every=max(config.steps // curve_points, 1) if curve_points else 0,
        **config.fit_kwargs(),
        **config.loss_kwargs(),
    )
    seconds = time.perf_counter() - start - paused
    policy = ChunkPolicy(config, net, obs_norm, act_norm)
    key = cache_key(config, ds.sha256, seed)
    path = CACHE_DIR / checkpoint_name(config, key)
    path.parent.mkdir(parents=True, exist_ok=True)
    every = max(config.steps // 200, 1)  # keep 200 points of the loss curve
    partial = path.with_suffix(".tmp")  # written whole, then renamed: never half a checkpoint
    torch.save(
        policy.state(
            seed=seed,
            dataset=str(ds.meta.get("style")),
            dataset_sha256=ds.sha256,
            key=key,
            train_seconds=seconds,
            loss_history=[
                float(np.mean(history[i : i + every])) for i in range(0, len(history), every)
            ],
            n_samples=len(obs),
            **({"curve": points} if curve is not None else {}),
        ),
        partial,
    )
    partial.replace(path)
    policy, meta = load_checkpoint(path)
    meta["path"] = str(path)
    return policy, meta


def evaluate(
    policy: ChunkPolicy,
    episodes: int = 100,
    seed: int = 0,
    *,
    n_action: int = 8,
    nfe: int | None = None,
    noise: str | None = None,
    record: int = 0,
    record_every: int = 1,
    reset_seeds: list[int] | None = None,
    start_states: np.ndarray | None = None,
    max_steps: int | None = None,
    trajectories: bool = False,
    env_kwargs: dict | None = None,
    progress: bool = True,
) -> dict:
    """Closed-loop evaluation from ``data.eval_reset_seeds(seed, episodes)``, all episodes batched.

    ``reset_seeds`` overrides the initial states (e.g. a dataset's ``reset_seeds``);
    ``start_states (episodes, 5)`` starts from given states instead (``env.reset_state_of``,
    at rest, the first observation repeated as history). ``max_steps`` ends episodes early
    (default: the env's 300-step limit); ``trajectories`` returns every episode's states;
    ``env_kwargs`` go to ``gym.make`` (e.g. ``{"success_threshold": 0.98}``).
    Every env steps in lock step, so one network call serves all unfinished episodes at each
    re-planning point (every ``n_action`` steps). Sampling noise comes from
    ``torch.Generator().manual_seed(seed)``.

    Returns dict with ``success`` (fraction with coverage > 0.95 within 300 steps), ``score``
    (mean over episodes of the maximum reward), per-episode arrays ``successes``, ``max_reward``,
    ``final_reward``, ``steps``, ``seconds``, ``frames`` (list of ``record`` lists of RGB
    frames, every ``record_every`` steps, for the first episodes) and, with ``trajectories``,
    ``states`` and ``actions`` (lists of ``(steps + 1, 5)`` and ``(steps, 2)`` arrays).
    """
    n_obs = policy.config.n_obs
    horizon = policy.config.horizon
    if not 1 <= n_action <= horizon:
        raise ValueError(f"n_action must be in [1, {horizon}], got {n_action}")
    envs = [gym.make(ENV_ID, **(env_kwargs or {})) for _ in range(episodes)]
    generator = torch.Generator().manual_seed(seed)
    seeds = data.eval_reset_seeds(seed, episodes) if reset_seeds is None else list(reset_seeds)
    if len(seeds) != episodes or (start_states is not None and len(start_states) != episodes):
        raise ValueError(f"need {episodes} reset seeds or start states")
    history = np.zeros((episodes, n_obs, 5))
    for i, (env, reset_seed) in enumerate(zip(envs, seeds, strict=True)):
        if start_states is None:
            obs, _ = env.reset(seed=reset_seed)
        else:
            obs, _ = env.reset(options={"reset_to_state": reset_state_of(start_states[i])})
        history[i] = obs
    states, actions = [[h[-1].copy()] for h in history], [[] for _ in range(episodes)]
    active = np.ones(episodes, dtype=bool)
    success = np.zeros(episodes, dtype=bool)
    max_reward = np.zeros(episodes)
    final_reward = np.zeros(episodes)
    steps = np.zeros(episodes, dtype=int)
    frames = [[env.render()] for env in envs[:record]]
    start = time.perf_counter()
    bar = tqdm(total=episodes, desc=f"eval {policy.config.objective}", disable=not progress)
    while active.any():
        idx = np.flatnonzero(active)
        chunks = policy.predict(history[idx], nfe=nfe, noise=noise, generator=generator)
        chunks = np.clip(chunks, 0.0, WORKSPACE)  # the action box; the env itself does not clip
        for j, i in enumerate(idx):
            env = envs[i]
            for action in chunks[j, :n_action]:
                obs, reward, terminated, truncated, _ = env.step(action)
                steps[i] += 1
                max_reward[i] = max(max_reward[i], reward)
                final_reward[i] = reward
                history[i] = np.concatenate([history[i, 1:], obs[None]])
                if trajectories:
                    states[i].append(obs)
                    actions[i].append(action)
                if i < record and steps[i] % record_every == 0:
                    frames[i].append(env.render())
                if terminated or truncated or steps[i] == max_steps:
                    success[i] = terminated
                    active[i] = False
                    bar.update(1)
                    break
        bar.set_postfix(success=f"{success.sum()}/{episodes - active.sum()}")
    bar.close()
    for env in envs:
        env.close()
    return {
        "success": float(success.mean()),
        "score": float(max_reward.mean()),
        "successes": success,
        "max_reward": max_reward,
        "final_reward": final_reward,
        "steps": steps,
        "seconds": time.perf_counter() - start,
        "frames": frames,
    } | (
        {"states": [np.array(x) for x in states], "actions": [np.array(x) for x in actions]}
        if trajectories
        else {}
    )


def open_loop_error(
    policy: ChunkPolicy,
    dataset: str = DEFAULT_DATA,
    samples: int = 4000,
    seed: int = 0,
    *,
    nfe: int | None = None,
    noise: str | None = None,
) -> np.ndarray:
    """Mean distance in pixels between predicted and demonstrated actions, per chunk index.

    ``samples`` time steps drawn without replacement (``numpy`` generator seeded with ``seed``)
    from the demonstrations of ``dataset``; the policy sees each step's true state history.
    Returns ``(horizon,)``: the error of the k-th action of the chunk. This is the open-loop
    fit, what training sees; the closed loop (``evaluate``) adds the drift it causes.
    """
    cfg = policy.config
    steps = demo_steps(data.load(dataset), cfg.n_obs, cfg.horizon, cfg.labels)
    histories, chunks = steps["histories"], steps["chunks"]
    pick = np.random.default_rng(seed).choice(len(chunks), min(samples, len(chunks)), False)
    generator = torch.Generator().manual_seed(seed)
    pred = policy.predict(histories[pick], nfe=nfe, noise=noise, generator=generator)
    return np.linalg.norm(pred - chunks[pick], axis=-1).mean(axis=0)


def bench_policy(quick: bool = False) -> dict[str, float]:
    """Training speed per P1 objective and the time of 100 batched evaluation episodes.

    Each objective trains a fresh policy for ``n`` steps (1000, or 200 with ``quick``) at the
    default config; the time for the default ``TrainConfig().steps`` is extrapolated from it
    (the per-step cost is constant). Evaluation runs 100 episodes (20 with ``quick``) of the
    briefly trained policies, which mostly run to the 300-step limit: an upper bound.
    """
    out = {}
    n = 200 if quick else 1000
    episodes = 20 if quick else 100
    full = TrainConfig().steps
    for objective in ("regression", "flow", "mip", "straight_flow", "residual_regression"):
        config = TrainConfig(objective=objective, steps=n)
        policy, meta = train(config, DEFAULT_DATA, seed=12345, progress=False, retrain=True)
        Path(meta["path"]).unlink()  # a benchmark run, not a result
        out[f"train_{objective}_s_per_{full}_steps"] = meta["train_seconds"] * full / n
        if objective in ("regression", "flow", "mip"):
            result = evaluate(policy, episodes=episodes, seed=0, progress=False)
            out[f"eval_{objective}_{episodes}_episodes_s"] = result["seconds"]
    return out
