"""Speed figures, printed (never asserted): ``python -m minipusht.bench [--quick]``.

- env steps/s: pure physics (the 10 PD substeps alone), a full ``step`` (physics, coverage,
  observation, info) on the raw env and through ``gymnasium.make``'s wrappers, and a
  gymnasium vector env (sync, and async with one process per core);
- the expert: seconds per episode, and the time to collect 200 demonstrations;
- a policy: training time (``train_eval.train`` at its default config) and 100 batched
  evaluation episodes (skipped with ``--no-policy``).
"""

from __future__ import annotations

import argparse
import os
import time

import gymnasium as gym
import numpy as np

from minipusht import ENV_ID, PushTEnv


def _rate(fn, n: int, repeats: int = 3) -> float:
    """Best of ``repeats`` runs (the machine may be shared: the best run is the least disturbed)."""
    best = float("inf")
    for _ in range(repeats):
        start = time.perf_counter()
        fn(n)
        best = min(best, time.perf_counter() - start)
    return n / best


def env_rates(n: int = 5000, seed: int = 0) -> dict[str, float]:
    """Steps per second of the physics alone and of full env steps (same action sequence)."""
    rng = np.random.default_rng(seed)
    # Targets near the block so that a good share of steps involve contacts.
    actions = rng.uniform(150.0, 360.0, size=(n, 2))
    floats = [(float(a[0]), float(a[1])) for a in actions]
    env = PushTEnv()
    env.reset(seed=seed)

    def physics(k):
        for a in floats[:k]:
            env.physics_step(*a)

    def full(k):
        for a in actions[:k]:
            env.step(a)

    wrapped = gym.make(ENV_ID)
    wrapped.reset(seed=seed)

    def through_make(k):
        for a in actions[:k]:
            _, _, terminated, truncated, _ = wrapped.step(a)
            if terminated or truncated:
                wrapped.reset()

    out = {"physics_only": _rate(physics, n)}
    env.reset(seed=seed)
    out["step_raw"] = _rate(full, n)
    out["step_gym_make"] = _rate(through_make, n)
    for mode, num in (("sync", 8), ("async", os.cpu_count() or 2)):
        envs = gym.make_vec(ENV_ID, num_envs=num, vectorization_mode=mode)
        envs.reset(seed=seed)
        batch = rng.uniform(150.0, 360.0, size=(n // num, num, 2))

        def vec(k, envs=envs, batch=batch):
            for a in batch[:k]:
                envs.step(a)

        out[f"vector_{mode}_x{num}"] = _rate(vec, len(batch)) * num
        envs.close()
    return out


def expert_rates(episodes: int = 20, seed: int = 0) -> dict[str, float]:
    from minipusht import data

    out = {}
    for style in ("deterministic", "multimodal"):
        result = data.expert_success(style, episodes, seed, progress=False)
        out[f"expert_{style}_s_per_episode"] = result["seconds_per_episode"]
    start = time.perf_counter()
    data.collect("deterministic", 200, seed=123, progress=False)
    out["collect_200_deterministic_s"] = time.perf_counter() - start
    return out


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--quick", action="store_true", help="fewer steps (noisier figures)")
    parser.add_argument("--no-policy", action="store_true", help="skip training/eval timing")
    args = parser.parse_args()
    n = 1000 if args.quick else 5000
    rates = env_rates(n)
    physics = rates["physics_only"]
    print(f"env steps/s over {n} steps (1 process unless noted):")
    for key, value in rates.items():
        print(f"  {key:22s} {value:9.0f} steps/s   ({value / physics:4.0%} of physics-only)")
    for key, value in expert_rates(5 if args.quick else 20).items():
        print(f"  {key:34s} {value:7.2f}")
    if not args.no_policy:
        import torch

        from minipusht.train_eval import bench_policy

        # One thread, as in training: these networks are too small to gain from a second one,
        # and two threads lose badly as soon as anything else shares the cores.
        torch.set_num_threads(1)

        for key, value in bench_policy(quick=args.quick).items():
            print(f"  {key:34s} {value:7.1f}")


if __name__ == "__main__":
    main()
