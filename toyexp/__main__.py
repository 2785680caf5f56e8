"""``python -m toyexp``: the paper's toy experiments (claims E1 and A3), tables and figures.

    python -m toyexp                                  # every task, 3 seeds, L2
    python -m toyexp --task projection:report --objectives regression mip mip@1 --seeds 0
    python -m toyexp --full                           # 256 wide, both conds and losses
    python -m toyexp --task lie --steps 250 1000 4000 # a training-length sweep
    python -m toyexp --shortcuts --jobs 1             # S1: CTM, LMD, MeanFlow vs MIP and flow

Wall times of the committed runs: ``toyexp/results/README.md``. See ``toyexp/runner.py`` for
the objective spec syntax and ``toyexp/tasks/*.py`` for the data and every metric.
"""

import argparse
import functools
import os
import shlex
import sys
import time
from pathlib import Path

import torch
from tqdm.auto import tqdm

from . import tasks
from .gcp import train
from .plumbing import cli, cluster, files, records, sweep
from .runner import (
    CONDS,
    FULL_OBJECTIVES,
    FULL_TASKS,
    LOSSES,
    SHORTCUT_OBJECTIVES,
    SHORTCUT_TASKS,
    make_jobs,
    network_groups,
    parse_spec,
    run_indexed_group,
    task_configs,
    warm_up,
)
from .task_report import report, shortcut_rows

DESCRIPTION = """\
Train every toy task x objective x seed, print one mean ± std table per task configuration and
write CSV tables and PNG figures to --out.

Tasks (name or name:config): sin_inverse (E1: y = sin(1/x)), reconstruction (A3: a scalar sum of
sines, 50 samples), projection (A3: piecewise rank-3 subspaces in R^8; configs resolvable and
report), lie (A3: components rotating at increasing speeds; configs resolvable and report).

Objective specs: name[variant]@nfe:noise, e.g. regression, flow@9, flow@1, flow@9:zero
(integrate from z = 0), flow@9:mean (average over z, with its spread), mip@1 (the one-step
read-out), tsd[appendix], straight_flow[toy_code]@9 (the authors' toy-code "straight flow"),
ctm, lmd, meanflow (few-step shortcut policies, 2 jumps; ctm@1 one jump), or the name of any
objective file added to toyexp/gcp/objectives/. Read-outs of the same objective share one trained
network. Default: each task's own list.
"""


def _task(text: str) -> str:
    try:
        task_configs(text)
    except ValueError as exc:
        raise argparse.ArgumentTypeError(f"{exc} (or 'all')") from None
    return text


def _spec(text: str):
    try:
        return parse_spec(text)
    except ValueError as exc:
        raise argparse.ArgumentTypeError(str(exc)) from None


def parse_args(argv=None) -> argparse.Namespace:
    parser = argparse.ArgumentParser(
        prog="python -m toyexp",
        description=DESCRIPTION,
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    parser.add_argument(
        "--task",
        nargs="+",
        type=_task,
        default=None,
        metavar="TASK",
        help=f"tasks to run: all (default) or any of {', '.join(tasks.TASKS)}, optionally "
        f"name:config (--full default: {' '.join(FULL_TASKS)})",
    )
    parser.add_argument(
        "--objectives",
        nargs="+",
        type=_spec,
        default=[],
        metavar="SPEC",
        help=f"objective specs (default: each task's list; --full: {' '.join(FULL_OBJECTIVES)})",
    )
    parser.add_argument(
        "--seeds",
        nargs="+",
        type=cli.SEED,
        default=[0, 1, 2],
        metavar="SEED",
        help="seeds for initialisation and noise (default: 0 1 2)",
    )
    parser.add_argument(
        "--steps",
        nargs="+",
        type=cli.count(1),
        default=[None],
        metavar="N",
        help="training steps; several values run a sweep (default: each task's config)",
    )
    parser.add_argument(
        "--cond",
        choices=[*CONDS, "both"],
        default=None,
        help="network conditioning (default: each task's, film except concat for "
        "sin_inverse; --full: both)",
    )
    parser.add_argument(
        "--loss",
        choices=["l2", "l1", "both"],
        default=None,
        help="training loss norm (default: l2; --full: both)",
    )
    parser.add_argument(
        "--full",
        action="store_true",
        help="closer to the paper's scale: 256 wide, 3 blocks, each task's full_steps, "
        "both conditionings and both losses, the report's modes on the resolvable tasks "
        "(its wall time: toyexp/results/README.md, full/)",
    )
    parser.add_argument(
        "--shortcuts",
        action="store_true",
        help="claim S1: the few-step shortcut policies beside MIP and flow "
        f"({' '.join(SHORTCUT_OBJECTIVES)}) on {' '.join(SHORTCUT_TASKS)} unless --objectives / "
        "--task say otherwise, training time end to end (CTM's and LMD's include their teacher "
        "flow's); also prints a training-time table and writes shortcuts.csv",
    )
    parser.add_argument(
        "--jobs",
        type=cli.JOBS,
        default=min(2, os.cpu_count() or 1),
        help="parallel training processes, one thread each (default: min(2, cores))",
    )
    parser.add_argument(
        "--out",
        type=Path,
        default=Path("outputs/toyexp"),
        help="directory for CSV and PNG files (default: outputs/toyexp)",
    )
    parser.add_argument(
        "--sequential",
        action="store_true",
        help="train every network alone (default: the seeds of each network up to 64 wide "
        "train together, train.fit_seeds, which gives the same networks bit for bit in less "
        "time; --shortcuts, whose training times compare networks, always trains them alone)",
    )
    parser.add_argument("--quiet", action="store_true", help="no progress bar")
    cluster.add_scheduler_option(parser)
    parser.add_argument(
        "--device",
        default="cpu",
        help=train.OptimConfig.__dataclass_fields__["device"].metadata["help"]
        + " (default: cpu); they sample there too",
    )
    args = parser.parse_args(argv)
    try:
        args.device = str(train.training_device(args.device))
    except ValueError as error:
        parser.error(str(error))
    if args.task is None:
        args.task = list(FULL_TASKS) if args.full else ["all"]
        args.task = list(SHORTCUT_TASKS) if args.shortcuts else args.task
    if args.shortcuts and not args.objectives:
        args.objectives = [parse_spec(s) for s in SHORTCUT_OBJECTIVES]
    if args.full and not args.objectives:
        args.objectives = [parse_spec(s) for s in FULL_OBJECTIVES]
    cond = args.cond or ("both" if args.full else None)
    loss = args.loss or ("both" if args.full else "l2")
    args.conds = None if cond is None else list(CONDS) if cond == "both" else [cond]
    args.losses = list(LOSSES) if loss == "both" else [loss]
    return args


def execute(
    jobs, workers: int, progress: bool, timed: bool = False, sequential: bool = False
) -> list[dict]:
    """Run ``jobs`` (in ``workers`` processes when > 1, ``toyexp.plumbing.sweep``) with a progress
    bar; ``timed``: warm each process up first (``warm_up``) and train every network alone, for
    training times that compare; ``sequential``: every network alone (else seeds together where
    ``runner.network_groups`` says; the same networks either way)."""
    bar = tqdm(total=len(jobs), desc="toyexp", unit="net", disable=not progress)
    setup = functools.partial(warm_up, jobs) if timed else None
    alone = timed or sequential
    groups = network_groups(jobs, batch_seeds=not alone)
    done = {}
    for index, group in sweep.run(
        run_indexed_group, enumerate(groups), workers, ordered=False, setup=setup
    ):
        done[index] = [_received(result) for result in group]
        bar.update(len(group))
    bar.close()
    # in the jobs' order, whichever finished first: the same rows in the same order on any
    # number of workers, here or on a cluster
    return [row for index in sorted(done) for row in done[index]]


def _received(result: dict) -> dict:
    """A worker's result with its predictions back as torch tensors (they travel as numpy
    arrays, ``runner.run_indexed_group``): converted once, here, for everything after."""
    preds = {label: {k: None if v is None else torch.from_numpy(v) for k, v in p.items()}
             for label, p in result["preds"].items()}  # fmt: skip
    return result | {"preds": preds}


def cli_jobs(args: argparse.Namespace) -> list:
    """The networks the command trains for ``args`` (``parse_args``'s), one ``runner.Job``
    each, longest first."""
    return make_jobs(args.task, args.objectives, seeds=args.seeds, steps=args.steps,
                     conds=args.conds, losses=args.losses, full=args.full,
                     device=args.device)  # fmt: skip


def main(argv=None) -> None:
    """Parse, then run holding ``--out`` (one run per results folder), Ctrl-C as one line."""
    args = parse_args(argv)
    cli.guard(_main, args, argv)


def _main(args: argparse.Namespace, argv) -> None:
    cluster.use_scheduler(args.scheduler, "python -m toyexp")
    with files.hold(args.out):
        _run(args, argv)


def _run(args: argparse.Namespace, argv) -> None:
    torch.set_num_threads(1)  # tiny networks: one thread each is fastest and never contends
    start = time.perf_counter()
    jobs = cli_jobs(args)
    results = execute(
        jobs, args.jobs, not args.quiet, timed=args.shortcuts, sequential=args.sequential
    )
    pairs = list(dict.fromkeys(tc for selector in args.task for tc in task_configs(selector)))
    printed, s1 = [], []
    for task, config in pairs:
        lines, summary = report(task, config, results, args)
        printed += lines
        s1 += shortcut_rows(task, config, summary) if args.shortcuts else []
    if s1:
        records.write_csv(args.out / "shortcuts.csv", s1, ".6g")
    wall = time.perf_counter() - start
    # A distilled row's train_s includes its teacher's, trained once and counted once here.
    train_s = sum(r["rows"][0]["train_s"] - r["rows"][0].get("teacher_s", 0.0) for r in results)
    command = ["python", "-m", "toyexp", *(sys.argv[1:] if argv is None else argv)]
    timing = (
        f"{len(jobs)} networks trained in {train_s:.0f} s of worker time; "
        f"total wall time {wall:.0f} s ({wall / 60:.1f} min) with {args.jobs} job(s)"
    )
    summary = f"{shlex.join(command)}\n{timing}"
    records.write_run_txt(args.out, command, timing)
    files.write_text(args.out / "tables.txt", "\n".join([*printed, "", summary]) + "\n")
    print(f"\nwrote {args.out}/\n{summary}")


if __name__ == "__main__":
    main()
