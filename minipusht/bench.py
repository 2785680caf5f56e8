"""Speed figures, printed (never asserted): ``python -m minipusht.bench [--quick]``.

- env steps/s: pure physics (the 10 PD substeps alone), a full ``step`` (physics, coverage,
  observation, info) on the raw env and through ``gymnasium.make``'s wrappers, and a
  gymnasium vector env (sync, and async with one process per core); beside them the reference
  gym-pusht on the same action stream in the same run, when it is importable (it needs
  pymunk < 7, so in a side environment: ``pip install gym-pusht tqdm`` there, then
  ``python -m minipusht.bench --no-policy`` with this repository on the path);
- the expert: seconds per episode, and the time to collect 200 demonstrations;
- a policy: training time (``policies.training.train`` at its default config) and 100 batched
  evaluation episodes (skipped with ``--no-policy``);
- training throughput against the machine's limit (``minipusht.bench_roofline``; alone with
  ``--roofline``): the CPU and PyTorch's CPU capability, the single-thread float32 and bfloat16
  matmul peaks (best of a few 1024 x 1024 products) and, for the recipe's U-Net and the MLPs
  (float32 and bfloat16 mixed precision), optimiser steps/s, the FLOP per step counted by
  ``torch.utils.flop_counter`` (``training.flop_per_step``), the achieved GFLOP/s, its fraction
  of the peak of its precision and the minutes per ``TrainConfig().steps`` steps, then the
  U-Net's convolutions alone as a measured bound, all in one run;
- the training cost of MIP against the shortcut policies of claim S1 (CTM and LMD end to end,
  their teacher flow included), in one run;
- with ``--threads``, instead of the rest: how to spend the 2 cores on training, one job with
  one thread, one job with two, and two one-thread jobs at once (processes), in steps/s summed
  over the jobs, for the recipe's U-Net and the 256 x 4 MLP.
"""

from __future__ import annotations

import argparse
import os
import time
from pathlib import Path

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
    reference = reference_env()
    if reference is not None:
        reference.reset(seed=seed)

        def gym_pusht(k):
            for a in actions[:k]:
                _, _, terminated, truncated, _ = reference.step(a)
                if terminated or truncated:
                    reference.reset()

        out["gym_pusht_step_gym_make"] = _rate(gym_pusht, n)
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


def reference_env():
    """gym-pusht's Push-T (state observations, no rendering) or None when not importable."""
    try:
        import gym_pusht  # noqa: F401
    except ImportError:
        return None
    return gym.make("gym_pusht/PushT-v0", obs_type="state", render_mode="rgb_array")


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


def _timed(fn) -> float:
    start = time.perf_counter()
    fn()
    return time.perf_counter() - start


def _optim(config, steps: int):
    """The optimisation timed for ``config``: its batch, rate and precision for ``steps``."""
    from toyexp.gcp.train import OptimConfig

    return OptimConfig(steps=steps, batch_size=config.batch_size, lr=config.lr,
                       precision=config.precision)  # fmt: skip


def _random_run(config) -> tuple:
    """(data, net, fit keyword arguments) for timing ``config``'s training: 20k rows of
    random data of the Push-T shapes and a freshly initialised network (seeded)."""
    import torch

    from minipusht.policies.chunk import FEATURE_DIMS, ChunkPolicy

    gen = torch.Generator().manual_seed(0)
    obs = torch.randn(20_000, config.n_obs * FEATURE_DIMS[config.obs], generator=gen)
    act = torch.randn(20_000, config.horizon, 2, generator=gen)
    torch.manual_seed(0)
    net = ChunkPolicy.build_net(config)
    return (obs, act), net, {"seed": 0, "progress": False}


def shortcut_costs(steps: int = 200) -> list[dict]:
    """Training cost of MIP and the few-step shortcut policies (claim S1) at the default config,
    measured back to back in one run: seconds per ``TrainConfig().steps`` steps (random data of
    the Push-T shapes, one thread) and end to end, where CTM and LMD add their teacher flow's
    training, as a multiple of MIP's."""
    from dataclasses import replace

    from minipusht.policies.chunk import ChunkPolicy, TrainConfig
    from toyexp.gcp import objectives
    from toyexp.gcp.train import fit

    per_run, full = {}, TrainConfig().steps
    for objective in ("mip", "flow", "ctm", "lmd", "meanflow"):
        config = TrainConfig(objective=objective)
        data, net, kw = _random_run(config)
        teacher = objectives.declared(objectives.get(objective), "TEACHER")
        if teacher is not None:  # an untrained flow costs what a trained one does
            flow = ChunkPolicy.build_net(replace(config, objective=teacher))
            kw["teacher"] = flow.requires_grad_(False)
        fit(objective, net, data, _optim(config, 10), **kw)  # warm-up
        timed = _optim(config, steps)
        seconds = _timed(lambda: fit(objective, net, data, timed, **kw))  # noqa: B023
        per_run[objective] = (seconds * full / steps, teacher)
    out = []
    for objective, (own, teacher) in per_run.items():
        total = own + (per_run[teacher][0] if teacher else 0.0)
        out.append({"objective": objective, "own_s": own, "end_to_end_s": total,
                    "vs_mip": total / per_run["mip"][0]})  # fmt: skip
    return out


def _fit_rate(changes: dict, threads: int, steps: int) -> float:
    """Steps/s of ``steps`` steps of ``fit`` (after a warm-up) for the regression policy of the
    default ``TrainConfig`` with ``changes``, on ``threads`` torch threads (random data)."""
    from dataclasses import replace

    import torch

    from minipusht.policies.chunk import TrainConfig
    from toyexp.gcp.train import fit

    torch.set_num_threads(threads)
    config = replace(TrainConfig(objective="regression"), **changes)
    data, net, kw = _random_run(config)
    fit("regression", net, data, _optim(config, 20), **kw)  # warm-up
    timed = _optim(config, steps)
    return steps / _timed(lambda: fit("regression", net, data, timed, **kw))


def threads_versus_jobs(steps: int = 400) -> list[dict]:
    """For the recipe's U-Net and the 256 x 4 MLP (float32, regression): the summed steps/s of
    one one-thread job, one two-thread job, and two one-thread jobs run at once in two
    processes (each timed by itself; they start together and take about as long)."""
    import multiprocessing
    from concurrent.futures import ProcessPoolExecutor

    out = []
    for name, changes in (
        ("U-Net 16x2 (the recipe)", {}),
        ("MLP 256x4", {"arch": "mlp", "hidden": 256, "depth": 4, "precision": "fp32"}),
    ):
        row = {"network": name, "1 job x 1 thread": _fit_rate(changes, 1, steps)}
        row["1 job x 2 threads"] = _fit_rate(changes, 2, steps)
        with ProcessPoolExecutor(2, mp_context=multiprocessing.get_context("spawn")) as pool:
            rates = pool.map(_fit_rate, [changes] * 2, [1, 1], [steps, steps])
            row["2 jobs x 1 thread"] = sum(rates)
        out.append(row)
    return out


def bench_policy(quick: bool = False) -> dict[str, float]:
    """Training speed per P1 objective and the time of 100 batched evaluation episodes.

    Each objective trains a fresh policy for ``n`` steps (1000, or 200 with ``quick``) at the
    default config; the time for the default ``TrainConfig().steps`` is extrapolated from it
    (the per-step cost is constant). Evaluation runs 100 episodes (20 with ``quick``) of the
    briefly trained policies, which mostly run to the 300-step limit: an upper bound.
    """
    from minipusht.policies.chunk import TrainConfig
    from minipusht.policies.evaluation import evaluate
    from minipusht.policies.training import DEFAULT_DATA, train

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


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--quick", action="store_true", help="fewer steps (noisier figures)")
    parser.add_argument("--no-policy", action="store_true", help="skip training/eval timing")
    parser.add_argument(
        "--threads",
        action="store_true",
        help="only: one training job with 1 or 2 threads against two 1-thread jobs at once",
    )
    parser.add_argument(
        "--roofline",
        action="store_true",
        help="only: the machine, the matmul peaks, training throughput against them and the "
        "U-Net's convolution bound (minipusht.bench_roofline)",
    )
    args = parser.parse_args()
    if args.roofline:  # torch only where it is needed (a side env for gym-pusht may lack it)
        from minipusht.bench_roofline import print_throughput

        print_throughput(quick=args.quick)
        return
    if args.threads:
        load = os.getloadavg()[0]
        print(f"training steps/s summed over the jobs (1-minute load before: {load:.2f}):")
        for row in threads_versus_jobs(100 if args.quick else 400):
            base = row["1 job x 1 thread"]
            cells = [f"{k} {v:6.1f} ({v / base:4.2f}x)" for k, v in row.items() if k != "network"]
            print(f"  {row['network']:24s} " + "; ".join(cells))
        return
    n = 1000 if args.quick else 5000
    rates = env_rates(n)
    physics = rates["physics_only"]
    print(f"env steps/s over {n} steps (1 process unless noted):")
    for key, value in rates.items():
        print(f"  {key:24s} {value:9.0f} steps/s   ({value / physics:4.0%} of physics-only)")
    if "gym_pusht_step_gym_make" in rates:
        ratio = rates["step_gym_make"] / rates["gym_pusht_step_gym_make"]
        print(f"  minipusht / gym-pusht through gym.make: {ratio:.2f}x")
    else:
        print("  gym-pusht is not importable here (it needs pymunk < 7): no reference figure")
    for key, value in expert_rates(5 if args.quick else 20).items():
        print(f"  {key:34s} {value:7.2f}")
    if not args.no_policy:
        import torch

        from minipusht.bench_roofline import print_throughput
        from minipusht.policies.chunk import TrainConfig

        # One thread, as in training: these networks are too small to gain from a second one,
        # and two threads lose badly as soon as anything else shares the cores.
        torch.set_num_threads(1)

        for key, value in bench_policy(quick=args.quick).items():
            print(f"  {key:34s} {value:7.1f}")
        print_throughput(quick=args.quick)
        print(f"training cost per {TrainConfig().steps} steps, one run (claim S1):")
        for row in shortcut_costs(50 if args.quick else 200):
            print(
                f"  {row['objective']:9s} own {row['own_s'] / 60:5.1f} min  end to end "
                f"{row['end_to_end_s'] / 60:5.1f} min  ({row['vs_mip']:.2f}x MIP)"
            )


if __name__ == "__main__":
    main()
