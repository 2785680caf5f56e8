"""Run policies on Push-T: closed-loop rollouts (all episodes batched) and the open-loop error.

    result = evaluate(policy, episodes=200, seed=0)   # success rate, mean max score (test states)
    error = open_loop_error(policy)                   # px per chunk index on the demonstrations

``evaluate`` takes any ``policies.Policy`` (a ``ChunkPolicy``, the nearest-neighbour policy, a
study's wrapper); ``render`` turns its recorded frames into figures.

An episode's result depends on the policy, ``seed``, its initial state and its index, never on
how many other episodes run beside it: each episode draws its sampling noise from a generator
of its own (``episode_generators``; ``PerEpisodeDraws`` splits every draw of a batch between
them), and the network always sees blocks of ``BLOCK`` rows (the active episodes, the last block
padded), since a CPU matrix product may round a row differently at another batch size. A row
moves within its block as episodes finish; on a block of fixed size its position does not
change its result (``tests/test_minipusht_evaluation.py`` compares ``evaluate(p, 3)`` with the
first 3 episodes of ``evaluate(p, 7)``, exactly).
"""

from __future__ import annotations

import time

import gymnasium as gym
import numpy as np
import torch
from tqdm.auto import tqdm

from minipusht import ENV_ID, data
from minipusht.env import WORKSPACE, reset_state_of
from minipusht.policies import Policy
from minipusht.policies.chunk import ChunkPolicy, demo_steps
from minipusht.policies.training import DEFAULT_DATA
from toyexp.gcp.batched import RANDOM_DRAWS, SeedDraws

# Rows per network call in ``evaluate``: fixed, so that a row's float rounding never depends on
# the batch; large, since a call of these small networks costs mostly its per-call overhead
# (a few padded rows are cheaper than more calls); prime, so that no other dimension of a draw
# (a horizon, the action's 2, an observation width: multiples of 5, 6 or 18) equals it and
# ``PerEpisodeDraws`` finds the batch dimension.
BLOCK = 61


class PerEpisodeDraws(SeedDraws):
    """``toyexp.gcp.batched.SeedDraws`` for a batch of K episodes, one generator each: a draw from
    ``placeholder`` of ``K * m`` rows gives each episode ``m`` consecutive rows from its own
    generator (``m = 1`` for one sample per row; flow's mean action draws ``n_samples`` rows per
    row after ``repeat_interleave``)."""

    def __init__(self, placeholder: torch.Generator, generators: list[torch.Generator]):
        super().__init__(placeholder, generators, 1)

    def __torch_function__(self, func, types, args=(), kwargs=None):
        if (kwargs or {}).get("generator") is self.placeholder and func in RANDOM_DRAWS:
            shape = tuple(args[0]) if len(args) == 1 and not isinstance(args[0], int) else args
            self.b = max(shape[0] // len(self.generators), 1)  # rows per episode of this draw
        return super().__torch_function__(func, types, args, kwargs)


def episode_generators(seed: int, episodes: int) -> list[torch.Generator]:
    """The sampling noise of episode 0..episodes-1: one ``torch.Generator`` each, seeded from
    ``data.stream_seed(data.SAMPLING_STREAM, seed, index)``, so that episode i draws the same
    numbers whatever runs beside it."""
    return [
        torch.Generator().manual_seed(data.stream_seed(data.SAMPLING_STREAM, seed, i))
        for i in range(episodes)
    ]


def plan(
    policy: Policy,
    histories: np.ndarray,
    generators: list[torch.Generator],
    **options,
) -> np.ndarray:
    """``policy.predict`` of ``histories (N, n_obs, 5)`` -> ``(N, horizon, 2)`` chunks, in
    blocks of ``BLOCK`` rows (the last one padded with copies of its last row, whose chunks are
    dropped), row i drawing its noise from ``generators[i]``. ``options``: ``nfe``, ``noise``."""
    placeholder, padding = torch.Generator(), torch.Generator().manual_seed(0)
    out = []
    for start in range(0, len(histories), BLOCK):
        block, mine = histories[start : start + BLOCK], generators[start : start + BLOCK]
        pad = BLOCK - len(block)
        block = np.concatenate([block, np.repeat(block[-1:], pad, axis=0)])
        with PerEpisodeDraws(placeholder, mine + [padding] * pad):
            chunks = policy.predict(block, generator=placeholder, **options)
        out.append(chunks[: BLOCK - pad])
    return np.concatenate(out)


def evaluate(
    policy: Policy,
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
    first_chunks: np.ndarray | None = None,
    max_steps: int | None = None,
    trajectories: bool = False,
    env_kwargs: dict | None = None,
    progress: bool = True,
) -> dict:
    """Closed-loop evaluation from ``data.test_reset_seeds(seed, episodes)``, all episodes batched.

    ``reset_seeds`` overrides the initial states (e.g. a dataset's ``reset_seeds``);
    ``start_states (episodes, 5)`` starts from given states instead (``env.reset_state_of``,
    at rest, the first observation repeated as history); ``first_chunks (episodes, horizon, 2)``
    are executed first, before the policy plans (rollouts that start with a chosen chunk).
    ``max_steps`` ends episodes early (default: the env's 300-step limit); ``trajectories``
    returns every episode's states; ``env_kwargs`` go to ``gym.make`` (e.g.
    ``{"success_threshold": 0.98}``).
    The default states are the test stream, for reported numbers; a choice of settings passes
    ``reset_seeds=data.validation_reset_seeds(...)`` instead. Every env steps in lock step, so
    the network calls at each re-planning point (every ``n_action`` steps) serve all unfinished
    episodes (``plan``); episode i's sampling noise comes from ``episode_generators(seed, ...)``.

    Returns dict with ``success`` (fraction with coverage > 0.95 within 300 steps), ``score``
    (mean over episodes of the maximum reward), per-episode arrays ``successes``, ``max_reward``,
    ``final_reward``, ``steps``, ``seconds``, ``frames`` (list of ``record`` lists of RGB
    frames, every ``record_every`` steps, for the first episodes) and, with ``trajectories``,
    ``states`` and ``actions`` (lists of ``(steps + 1, 5)`` and ``(steps, 2)`` arrays).
    """
    if not isinstance(episodes, int | np.integer) or episodes < 1:
        raise ValueError(f"episodes must be an integer >= 1, got {episodes!r}")
    n_obs = policy.n_obs
    horizon = policy.horizon
    if not 1 <= n_action <= horizon:
        raise ValueError(f"n_action must be in [1, {horizon}], got {n_action}")
    envs = [gym.make(ENV_ID, **(env_kwargs or {})) for _ in range(episodes)]
    generators = episode_generators(seed, episodes)
    seeds = data.test_reset_seeds(seed, episodes) if reset_seeds is None else list(reset_seeds)
    if len(seeds) != episodes or (start_states is not None and len(start_states) != episodes):
        raise ValueError(f"need {episodes} reset seeds or start states")
    if first_chunks is not None and len(first_chunks) != episodes:
        raise ValueError(f"need {episodes} first chunks, got {len(first_chunks)}")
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
    bar = tqdm(total=episodes, desc=f"eval {policy.name}", disable=not progress)
    while active.any():
        idx = np.flatnonzero(active)
        if first_chunks is not None:  # the first planning point: every episode is active
            chunks, first_chunks = np.asarray(first_chunks, dtype=float), None
        else:
            chunks = plan(policy, history[idx], [generators[i] for i in idx], nfe=nfe, noise=noise)
        chunks = np.clip(chunks, 0.0, WORKSPACE)  # the action box (the env clips too)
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
