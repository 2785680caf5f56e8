"""``python -m toyexp.bench``: wall time per task and objective, and training throughput.

Trains one seed of every network of each task's default configuration and objective list
(exactly what ``python -m toyexp`` trains per seed), in this process with one thread, and
prints per network the training time, the evaluation time of its read-outs, and the achieved
throughput in optimiser steps and training samples per second. The last lines extrapolate to
the default run (3 seeds, one worker). Figures depend on the machine and on whatever else runs
on it; the command prints the 1-minute load average next to them for that reason.

    python -m toyexp.bench                      # every task, default steps
    python -m toyexp.bench --task lie --steps 200
    python -m toyexp.bench --batching           # seeds trained in turn against batched
    python -m toyexp.bench --rounding           # how far a 1e-6 change carries a trained net
    python -m toyexp.bench --roofline [--full]  # FLOP per step, GFLOP/s against the matmul peak

``--batching`` times instead, in one run, 3 seeds trained one after the other against 3 seeds
trained as one batched model (``train.fit_seeds``; the same networks bit for bit), for the
default toy network (64 wide, batch 50) and the ``--full`` one (256 wide), regression and MIP.
Each figure is the best of 3 repeats; the ratios are to one seed (``fit``) timed in the same
run.

``--roofline`` puts the run against the machine's limit: per network of the default run (or of
``--full``), the FLOP of one training step (loss and backward on one batch, counted by
``torch.utils.flop_counter``: matmuls only, so the optimiser and the elementwise work count for
nothing), the steps/s of a short timed training, the achieved GFLOP/s and its fraction of the
single-thread float32 matmul peak measured in the same run; then, summed over the whole run (3
seeds, every network's own steps), the time the counted FLOP would take at that peak on 2 cores
(a floor no trainer beats) beside the time at the measured rates.
"""

import argparse
import os
import time
from dataclasses import replace

import torch

from . import runner, tasks
from .gcp import nets, objectives, train
from .plumbing import cli
from .runner import make_jobs, run_job, task_configs


def _load_average() -> float:
    """The 1-minute load average (nan where the OS has none), printed beside timings."""
    return os.getloadavg()[0] if hasattr(os, "getloadavg") else float("nan")


def _best(fn, repeats: int = 3) -> float:
    fn()  # warm-up
    best = float("inf")
    for _ in range(repeats):
        start = time.perf_counter()
        fn()
        best = min(best, time.perf_counter() - start)
    return best


def batching(steps: int = 300) -> list[dict]:
    """Seconds for ``steps`` steps of: one seed, 3 seeds one after the other and 3 seeds
    batched; one thread, random data of the sin task's shapes (1 -> 1), the default and the
    ``--full`` width."""
    seeds, out = [0, 1, 2], []
    gen = torch.Generator().manual_seed(0)
    data = [(torch.randn(200, 1, generator=gen), torch.randn(200, 1, generator=gen)) for _ in seeds]
    for hidden in (64, 256):
        for name in ("regression", "mip"):

            def build(seed, hidden=hidden):
                torch.manual_seed(seed)
                return nets.ConditionalMLP(1, 1, hidden=hidden, depth=3)

            config = train.OptimConfig(steps=steps, batch_size=50, lr=1e-3)

            def one(name=name, build=build, config=config):
                train.fit(name, build(0), data[0], config, seed=0, progress=False)

            def sequential(name=name, build=build, config=config):
                for d, s in zip(data, seeds, strict=True):
                    train.fit(name, build(s), d, config, seed=s, progress=False)

            def together(name=name, build=build, config=config):
                train.fit_seeds(name, [build(s) for s in seeds], data, config, seeds=seeds,
                                progress=False)  # fmt: skip

            out.append({
                "network": f"{name} {hidden}x3, batch 50",
                "one seed": _best(one),
                "3 seeds in turn": _best(sequential),
                "3 seeds batched": _best(together),
            })  # fmt: skip
    return out


def matmul_peak_gflops(size: int = 1024, repeats: int = 5, dtype: str = "fp32") -> float:
    """Single-thread matmul rate in ``dtype`` ("fp32" or "bf16"; best of ``repeats`` products
    of two size^2 matrices)."""
    gen = torch.Generator().manual_seed(0)
    torch_dtype = {"fp32": torch.float32, "bf16": torch.bfloat16}[dtype]
    a, b = (torch.randn(size, size, generator=gen).to(torch_dtype) for _ in range(2))
    return 2 * size**3 / _best(lambda: a @ b, repeats) / 1e9


def rounding(steps=(100, 300, 1000), seeds=(0, 1, 2)) -> list[dict]:
    """Regression's reconstruction L2 per seed after each of ``steps``, trained three ways:
    alone (``--sequential``), the seeds together (``run_seeds``, the default runner; the same
    networks bit for bit), and alone with the learning rate scaled by 1 + 1e-6 (a perturbation
    of the size of float rounding, as a yardstick for how chaotic the training itself is)."""
    spec, out = runner.parse_spec("regression"), []
    module, data = tasks.get("reconstruction"), runner.task_data("reconstruction", "report")
    for n in steps:
        jobs = sorted(runner.make_jobs(["reconstruction:report"], [spec], seeds=list(seeds),
                                       steps=[n], conds=None, losses=["l2"], full=False),
                      key=lambda job: job.seed)  # fmt: skip
        nudged = []
        for job in jobs:
            net = runner.network(job, objectives.get("regression"))
            config = runner.optim_config(job)
            config = replace(config, lr=config.lr * (1 + 1e-6))
            train.fit("regression", net, (data.train_obs, data.train_act), config, seed=job.seed,
                      progress=False, norm=job.loss)  # fmt: skip
            pred, _ = runner.predict(spec, net, data, 1, torch.Generator().manual_seed(0))
            nudged.append(module.evaluate(pred, data)["l2"])
        ways = {
            "alone": [runner.run_job(job) for job in jobs],
            "seeds together": runner.run_seeds(tuple(jobs)),
        }
        out += [{"steps": n, "trained": way, "l2": [r["rows"][0]["l2"] for r in results]}
                for way, results in ways.items()]  # fmt: skip
        out.append({"steps": n, "trained": "alone, lr x (1 + 1e-6)", "l2": nudged})
    return out


def _flop_per_step(job, name: str, hparams: dict) -> int:
    """FLOP (matmuls) of one training step of ``job``'s network for objective ``name`` on one
    batch of its data (``train.flop_per_step``; a distilled objective's teacher forward passes
    included)."""
    module, data = objectives.get(name), runner.task_data(job.task, job.config)
    batch = min(job.resolved_config().batch_size, data.train_obs.shape[0])
    extra = {}
    if objectives.declared(module, "TEACHER") is not None:
        teacher = runner.network(job, objectives.get(module.TEACHER)).requires_grad_(False)
        extra = {"teacher": teacher}
    obs, act = data.train_obs[:batch], data.train_act[:batch]
    net = runner.network(job, module)
    return train.flop_per_step(module, net, obs, act, norm=job.loss, **hparams, **extra)


def roofline(full: bool = False, timed_steps: int = 200) -> tuple[float, int, list[dict]]:
    """``(fp32 matmul peak in GFLOP/s, seeds, one row per network of seed 0)`` for the networks
    ``python -m toyexp`` (or ``--full``) trains: each row has the network, its counted FLOP per
    step, its run steps, and the steps/s of ``timed_steps`` steps of ``fit`` (as the runner
    trains it alone), one thread."""
    from .__main__ import cli_jobs, parse_args

    args = parse_args(["--full"] if full else [])
    seeds = len(args.seeds)
    args.seeds = [args.seeds[0]]
    jobs = cli_jobs(args)
    peak, rows = matmul_peak_gflops(), []
    for job in jobs:
        name, hparams = job.specs[0].name, job.specs[0].hparams
        short = replace(job, steps=timed_steps)
        teacher = objectives.declared(objectives.get(name), "TEACHER")
        if teacher is not None:
            hparams = {**hparams, "teacher": runner._train(short, teacher, {})[0]}
        runner._train(replace(job, steps=5), name, hparams)  # warm-up
        seconds = runner._train(short, name, hparams)[2]
        variant = f"[{job.specs[0].variant}]" if job.specs[0].variant else ""
        config = job.resolved_config()
        rows.append({
            "network": f"{job.task}:{job.config} {name}{variant} {config.hidden}x{config.depth} "
                       f"{job.cond} {job.loss}",
            "flop_per_step": _flop_per_step(job, name, job.specs[0].hparams),
            "steps": config.steps,
            "steps_per_s": timed_steps / seconds,
            "teacher": teacher is not None,
        })  # fmt: skip
    return peak, seeds, rows


def layer_costs(rows: int, width: int, repeats: int = 500) -> dict[str, float]:
    """Microseconds of one ``nn.Linear(width, width)`` forward and backward on ``rows`` rows
    (best of 5 x ``repeats`` after as many to warm up, one thread) against its three matmuls
    alone (the forward and the two gradients), and of a tanh GELU and a layer norm forward on
    the same activations: where the time of a small network's step goes besides its FLOP."""
    gen = torch.Generator().manual_seed(0)
    x = torch.randn(rows, width, generator=gen, requires_grad=True)
    layer, grad = torch.nn.Linear(width, width), torch.randn(rows, width, generator=gen)
    w, xd = layer.weight.detach(), x.detach()

    def each(fn) -> float:
        return 1e6 * _best(lambda: [fn() for _ in range(repeats)], 5) / repeats

    return {
        "linear forward + backward": each(lambda: layer(x).backward(grad)),
        "its three matmuls alone": each(lambda: (xd @ w.t(), grad @ w, grad.t() @ xd)),
        "tanh GELU forward": each(lambda: torch.nn.functional.gelu(xd, approximate="tanh")),
        "layer norm forward": each(lambda: torch.nn.functional.layer_norm(xd, (width,))),
    }


def print_roofline(peak: float, seeds: int, rows: list[dict], *, cores: int, full: bool) -> None:
    """``roofline``'s rows as a table, then the whole run's FLOP floor against its time at the
    measured rates (``seeds`` seeds of every network, spread evenly over ``cores`` workers)."""
    load = _load_average()
    run = "python -m toyexp" + (" --full" if full else "")
    print(f"{run}: one seed of each network, one thread; float32 matmul peak {peak:.0f} GFLOP/s; "
          f"1-minute load {load:.2f}")  # fmt: skip
    head = f"{'network':62s} {'MFLOP/step':>10s} {'steps/s':>8s} {'GFLOP/s':>8s} {'of peak':>7s}"
    print(head + "\n" + "-" * len(head))
    flop = seconds = 0.0
    for row in rows:
        rate = row["flop_per_step"] * row["steps_per_s"] / 1e9
        mark = " (teacher's forward passes included)" if row["teacher"] else ""
        print(f"{row['network']:62s} {row['flop_per_step'] / 1e6:10.2f} "
              f"{row['steps_per_s']:8.0f} {rate:8.2f} {rate / peak:7.1%}{mark}")  # fmt: skip
        flop += seeds * row["steps"] * row["flop_per_step"]
        seconds += seeds * row["steps"] / row["steps_per_s"]
    floor = flop / (cores * peak * 1e9)
    rate = flop / seconds / 1e9
    print(f"\n{run}, {seeds} seeds: {flop / 1e12:.1f} TFLOP counted; at the matmul peak on "
          f"{cores} cores {floor / 60:.2f} min; at the rates above, every network alone, "
          f"{seconds / cores / 60:.1f} min of training ({rate:.1f} GFLOP/s per core, "
          f"{rate / peak:.1%} of peak)")  # fmt: skip


def main(argv=None) -> None:
    parser = argparse.ArgumentParser(
        prog="python -m toyexp.bench",
        description="Time one seed of every network of the default toy run and print the "
        "training throughput.",
    )
    parser.add_argument(
        "--task", nargs="+", default=["all"], choices=["all", *tasks.TASKS], help="tasks to time"
    )
    parser.add_argument(
        "--steps",
        type=cli.count(1),
        default=None,
        help="override the training steps (with --roofline: the steps timed per network, "
        "default 200)",
    )
    parser.add_argument("--seed", type=cli.SEED, default=0, help="seed of the timed networks")
    parser.add_argument(
        "--batching", action="store_true", help="time seeds trained in turn and batched"
    )
    parser.add_argument(
        "--rounding",
        action="store_true",
        help="a trained toy network alone, among its seeds, and after a 1e-6 change of the "
        "learning rate",
    )
    parser.add_argument(
        "--roofline",
        action="store_true",
        help="FLOP per step and GFLOP/s of every network against the matmul peak, and the run's "
        "FLOP floor on 2 cores",
    )
    parser.add_argument("--full", action="store_true", help="with --roofline: the --full run")
    args = parser.parse_args(argv)
    if args.full and not args.roofline:
        parser.error("--full goes with --roofline")
    if args.roofline and (args.task != ["all"] or args.batching or args.rounding):
        parser.error("--roofline times the whole run: it takes no --task, --batching, --rounding")
    torch.set_num_threads(1)
    if args.rounding:
        print("regression on reconstruction:report (64 wide, 50 samples): L2 per seed 0 1 2")
        for row in rounding():
            cells = " ".join(f"{v:.5f}" for v in row["l2"])
            print(f"{row['steps']:5d} steps  {row['trained']:32s} {cells}")
        return
    if args.roofline:
        print_roofline(*roofline(args.full, args.steps or 200), cores=2, full=args.full)
        width = 256 if args.full else 64
        costs = layer_costs(50, width)
        print(f"one layer of {width} on 50 rows, one thread: "
              + "; ".join(f"{k} {v:.0f} us" for k, v in costs.items()))  # fmt: skip
        return
    if args.batching:
        load = _load_average()
        print(f"{args.steps or 300} steps, one thread, best of 3; 1-minute load {load:.2f}")
        for row in batching(args.steps or 300):
            base = row["one seed"]
            cells = [f"{k} {v:5.2f} s ({v / base:4.2f}x)" for k, v in row.items() if k != "network"]
            print(f"{row['network']:26s} " + "; ".join(cells))
        return
    start = time.perf_counter()
    jobs = make_jobs(
        args.task,
        [],
        seeds=[args.seed],
        steps=[args.steps],
        conds=None,
        losses=["l2"],
        full=False,
    )
    order = {tc: i for i, tc in enumerate(tc for s in args.task for tc in task_configs(s))}
    jobs.sort(key=lambda job: order[(job.task, job.config)])
    # Warm-up (first-call allocations and kernel selection), so the first row is not inflated.
    run_job(replace(jobs[0], steps=5))
    head = f"{'task':24s} {'network (read-outs)':58s} {'steps':>6s} {'train s':>8s} "
    head += f"{'eval s':>7s} {'steps/s':>8s} {'samples/s':>10s}"
    print(head + "\n" + "-" * len(head))
    per_task: dict[str, float] = {}
    for job in jobs:
        result = run_job(job)
        row = result["rows"][0]
        train_s = row["train_s"]
        eval_s = sum(r["eval_s"] for r in result["rows"])
        config = job.resolved_config()
        batch = min(config.batch_size, config.n_train)
        readouts = ", ".join(spec.label for spec in job.specs)
        name = f"{job.task}:{job.config}"
        print(
            f"{name:24s} {readouts[:58]:58s} {row['steps']:6d} {train_s:8.2f} {eval_s:7.2f} "
            f"{row['steps'] / train_s:8.0f} {row['steps'] * batch / train_s:10.0f}"
        )
        per_task[name] = per_task.get(name, 0.0) + train_s + eval_s
    print()
    for name, seconds in per_task.items():
        print(f"{name:24s} {seconds:7.1f} s per seed -> {3 * seconds / 60:5.1f} min for 3 seeds")
    total = sum(per_task.values())
    load = _load_average()
    print(
        f"all timed networks: {total:.0f} s; a 3-seed run with one worker needs about "
        f"{3 * total / 60:.1f} min plus reporting. Wall time {time.perf_counter() - start:.0f} s, "
        f"1-minute load average {load:.2f} on {os.cpu_count()} cores."
    )


if __name__ == "__main__":
    main()
