"""Command line: ``python -m minipusht --help`` lists the commands: data and policies
(``collect``, ``expert``, ``train``, ``eval``, ``zoo``) and one command per study, built from
the one list of studies ``minipusht.studies.NAMES`` (``p1``, ``recipe``, ``lipschitz``, ...
``precision``)."""

from __future__ import annotations

import argparse
import contextlib
import sys
import time
from pathlib import Path

from minipusht import studies
from minipusht.config_options import add_config_options as _add_config_options
from minipusht.config_options import train_config as _train_config
from minipusht.expert import STYLES
from toyexp.plumbing import cli, cluster, files, records


def _collect(args: argparse.Namespace) -> None:
    from minipusht import data

    start = time.perf_counter()
    ds = data.collect(args.style, args.episodes, args.seed, progress=not args.quiet)
    seconds = time.perf_counter() - start
    out = (
        Path(args.out)
        if args.out
        else data.DATA_DIR / (data.default_name(args.style, args.seed, args.episodes) + ".npz")
    )
    digest = data.save(ds, out)
    print(
        f"{out}: {ds.n_episodes} demos ({ds.meta['attempts']} attempts), {len(ds.actions)} steps, "
        f"{out.stat().st_size / 1e6:.2f} MB, {seconds:.1f} s, sha256 {digest[:16]}"
    )


def _expert(args: argparse.Namespace) -> None:
    from minipusht.data import expert_success

    for style in args.styles:
        result = expert_success(style, args.episodes, args.seed, progress=not args.quiet)
        print(
            f"{style:13s} success {result['success']:.2f} over {args.episodes} seeded states, "
            f"mean steps {result['mean_steps']:.0f}, {result['seconds_per_episode']:.3f} s/episode"
        )


def _threads(args: argparse.Namespace) -> None:
    """``--threads`` for this process: one torch thread unless told (float reductions depend
    on the thread count; run.txt and checkpoints record it)."""
    import torch

    torch.set_num_threads(args.threads)


def _train(args: argparse.Namespace) -> None:
    from minipusht.policies.training import train

    _threads(args)
    config = _train_config(args)
    policy, meta = train(
        config, args.data, args.seed, progress=not args.quiet, retrain=args.retrain
    )
    print(
        f"{meta['path']}: {config.objective} seed {args.seed}, {policy.n_parameters()} parameters, "
        f"trained in {meta['train_seconds']:.0f} s, final loss {meta['loss_history'][-1]:.4f}"
    )


def _eval(args: argparse.Namespace) -> None:
    from minipusht.policies.evaluation import evaluate
    from minipusht.policies.render import rollout_gif
    from minipusht.policies.training import load_checkpoint
    from minipusht.studies.common import n_action

    _threads(args)
    policy, meta = load_checkpoint(args.checkpoint)
    result = evaluate(
        policy,
        args.episodes,
        args.seed,
        n_action=n_action(policy) if args.n_action is None else args.n_action,
        nfe=args.nfe,
        noise=args.noise,
        record=4 if args.gif else 0,
        progress=not args.quiet,
    )
    print(
        f"{policy.config.objective} (seed {meta.get('seed')}): success {result['success']:.3f}, "
        f"mean max score {result['score']:.3f} over {args.episodes} episodes "
        f"in {result['seconds']:.1f} s"
    )
    if args.gif:
        rollout_gif({str(i): f for i, f in enumerate(result["frames"])}, Path(args.gif))
        print(f"wrote {args.gif}")
    if args.open_loop:
        from minipusht.policies.evaluation import open_loop_error

        err = open_loop_error(policy, args.data, seed=args.seed, nfe=args.nfe, noise=args.noise)
        picks = ", ".join(f"{k}: {err[k]:.1f}" for k in sorted({0, 3, 7, len(err) - 1}))
        print(f"open-loop error on 4000 demonstration steps, px by chunk index: {picks}")


def _study(args: argparse.Namespace) -> None:
    """Run one study with the options parsed from its declaration, then record the command
    line, seeds, git commit and wall time in ``<command>_run.txt`` beside its results. A command
    that only reads results (``--table``, ``--compare``) does not hold the folder, so it can read
    a search that is still running."""
    reads_only = not studies.get(args.command).records_run(args)
    with contextlib.nullcontext() if reads_only else files.hold(out_dir_of(args)):
        _study_locked(args)  # one run per results folder


def _study_locked(args: argparse.Namespace) -> None:
    _threads(args)
    study = studies.get(args.command)
    start = time.perf_counter()
    study.from_args(args)
    wall = time.perf_counter() - start
    if study.records_run(args):
        records.write_run_txt(
            out_dir_of(args),
            ["python", "-m", "minipusht", *args.argv],
            f"seeds {' '.join(map(str, args.seeds))}",
            f"wall time {wall:.0f} s ({wall / 60:.1f} min)",
            name=f"{args.command}_run.txt",
        )
        print(f"{args.command}: {wall:.0f} s")


def _zoo(args: argparse.Namespace) -> None:
    from minipusht.policies import zoo
    from toyexp.plumbing import checks

    names = args.study or studies.with_zoo()
    entries = list(dict.fromkeys(e for s in names for e in studies.needs(s, tuple(args.seeds))))
    if args.list:
        done = {e: zoo.trained(e) for e in entries}
        for e, record in done.items():
            if record is None:
                print(f"missing            {e.label}")
                continue
            machine = record["machine"]
            machine = checks.describe(machine) if machine else "machine not recorded"
            print(f"cached  {record['train_seconds'] / 60:5.1f} min  {e.label}  ({machine})")
        beyond = [label for s in names if studies.get(s).untrained
                  for seed in args.seeds for label in studies.get(s).untrained(seed)]  # fmt: skip
        for label in beyond:
            print(f"missing            {label} (trained by the study, not the zoo)")
        records = [r for r in done.values() if r is not None]
        hours = sum(r["train_seconds"] for r in records) / 3600
        unrecorded = sum(not r["machine"] for r in records)
        print(
            f"{len(records)} cached, {len(entries) + len(beyond) - len(records)} missing; the "
            f"cached ones record {hours:.1f} h of training (each timed beside the jobs running "
            f"then); {unrecorded} of them do not record the machine that trained them"
        )
        return
    _threads(args)
    zoo.prepare(
        entries, args.jobs, progress=not args.quiet, threads=args.threads, device=args.device
    )
    print(f"all {len(entries)} policies of {', '.join(names)} are trained")
    if args.ship:
        zoo.ship(entries)
        print(f"shipped in {zoo.SHIPPED_DIR} (float16)")


def _device(text: str) -> str:
    """An argparse ``type``: a device this machine has (``toyexp.gcp.train.training_device``)."""
    from toyexp.gcp.train import training_device

    try:
        return str(training_device(text))
    except ValueError as error:
        raise argparse.ArgumentTypeError(str(error)) from None


def _add_run_options(p: argparse.ArgumentParser) -> None:
    """``--threads`` and ``--quiet``, shared by the commands that train or evaluate policies."""
    p.add_argument(
        "--threads",
        type=cli.count(1),
        default=1,
        help="torch threads (default 1: float reductions depend on the thread count, and "
        "run.txt and checkpoints record it)",
    )
    p.add_argument("--quiet", action="store_true", help="no progress bars")


def _add_study(sub, name: str) -> None:
    """The subcommand of study ``name``, from its declaration (``studies.Study``): every
    study's options with its defaults, its own, and ``--scheduler`` for the studies that train
    through the zoo (the others train inside their own tasks, whose checkpoints and curves would
    stay on the workers)."""
    study = studies.get(name)
    summary = study.help_line()
    p = sub.add_parser(
        name,
        help=summary,
        description=study.description
        or f"{summary}. Trains missing policies through the zoo, evaluates, and writes "
        f"{name}*.csv, {name}*.png and {name}_run.txt to --out (default outputs/minipusht/{name}; "
        "the committed results: --out minipusht/results).",
    )
    study.add_to(p)
    _add_run_options(p)
    if study.needs is not None:
        cluster.add_scheduler_option(p)
    for option in study.options:
        option.add_to(p)
    p.set_defaults(func=_study)


def out_dir_of(args: argparse.Namespace) -> Path:
    """Where the study command ``args`` writes (``--out``, else outputs/minipusht/<command>)."""
    from minipusht.studies import common

    return common.out_dir(args.command, args.out)


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="python -m minipusht",
        description="Push-T in pymunk: scripted expert, demonstrations, closed-loop studies.",
    )
    sub = parser.add_subparsers(dest="command", required=True)

    p = sub.add_parser(
        "collect",
        help="collect expert demonstrations into minipusht/data/",
        description="Roll out the scripted expert and keep the successful episodes "
        "(--episodes of them) in a compressed .npz with a checksum.",
    )
    p.add_argument("--style", choices=STYLES, default="deterministic", help="expert style")
    p.add_argument("--episodes", type=int, default=200, help="successful demos to keep")
    p.add_argument("--seed", type=cli.SEED, default=0, help="seeds resets and the expert")
    p.add_argument("--out", default=None, help="output path (default: minipusht/data/<name>.npz)")
    p.add_argument("--quiet", action="store_true", help="no progress bar")
    p.set_defaults(func=_collect)

    p = sub.add_parser(
        "expert",
        help="measure the expert's success rate per style",
        description="Success rate of the scripted expert over seeded random initial states.",
    )
    p.add_argument("--styles", nargs="+", choices=STYLES, default=list(STYLES))
    p.add_argument("--episodes", type=int, default=100)
    p.add_argument("--seed", type=cli.SEED, default=0)
    p.add_argument("--quiet", action="store_true")
    p.set_defaults(func=_expert)

    from minipusht.policies.training import DEFAULT_DATA

    p = sub.add_parser(
        "train",
        help="train a chunked policy (cached under .cache/minipusht/)",
        description="Train one objective on a demonstration dataset. Checkpoints are cached by "
        "(config, dataset checksum, seed): an identical request loads instead of retraining.",
    )
    _add_config_options(p)
    p.add_argument(
        "--preset",
        choices=["paper"],
        default=None,
        help="paper: the authors' Push-T recipe (an MLP 512 wide, 8 blocks, expansion 4, "
        "dropout 0.1; state observations; batch 1024, 300k steps, AdamW 1e-4, 20%% warm-up, EMA "
        "0.995, clip 10; their loss: averaged over the horizon, times 0.1): for a GPU; flags given "
        "beside it win",
    )
    p.add_argument("--data", default=DEFAULT_DATA, help="dataset name in minipusht/data/ or a path")
    p.add_argument("--seed", type=cli.SEED, default=0)
    p.add_argument("--retrain", action="store_true", help="ignore an existing checkpoint")
    _add_run_options(p)
    p.set_defaults(func=_train)

    p = sub.add_parser(
        "eval",
        help="closed-loop evaluation of a checkpoint",
        description="Success rate (coverage > 0.95 within 300 steps) and mean max score over "
        "seeded initial states; all episodes run batched.",
    )
    p.add_argument("--checkpoint", required=True)
    p.add_argument("--episodes", type=int, default=100)
    p.add_argument("--seed", type=cli.SEED, default=0, help="initial states and sampling noise")
    p.add_argument(
        "--n-action", type=int, default=None, help="actions executed per chunk (default: half)"
    )
    p.add_argument("--nfe", type=int, default=None, help="function evaluations (objective default)")
    p.add_argument("--noise", default=None, help="sampling noise mode (objective default)")
    p.add_argument("--gif", default=None, help="also write a GIF of the first 4 episodes here")
    p.add_argument(
        "--open-loop",
        action="store_true",
        help="also print the open-loop action error per chunk index on --data's demonstrations",
    )
    p.add_argument("--data", default=DEFAULT_DATA, help="demonstrations for --open-loop")
    _add_run_options(p)
    p.set_defaults(func=_eval)

    p = sub.add_parser(
        "zoo",
        help="train (or list) the policies the studies use",
        description="Every (objective, variant, loss, dataset, chunk, seed) the studies "
        "evaluate, trained once into the checkpoint cache; resumable.",
    )
    p.add_argument(
        "--study", nargs="+", choices=studies.with_zoo(), default=None, help="default: all"
    )
    p.add_argument("--seeds", type=cli.SEED, nargs="+", default=[0])
    p.add_argument("--jobs", type=cli.JOBS, default=2, help="policies trained at once (processes)")
    p.add_argument("--list", action="store_true", help="only list them, cached or missing")
    p.add_argument(
        "--ship",
        action="store_true",
        help="copy their checkpoints into minipusht/checkpoints/ (all shipped ones within "
        "minipusht.policies.zoo.SHIP_LIMIT_MB)",
    )
    p.add_argument(
        "--device",
        type=_device,
        default="cpu",
        help="where the missing policies train: cpu (default) or cuda where available (not part "
        "of their cache key; the studies then evaluate them on the CPU)",
    )
    _add_run_options(p)
    cluster.add_scheduler_option(p)
    p.set_defaults(func=_zoo)

    for name in studies.NAMES:
        _add_study(sub, name)
    return parser


def main(argv: list[str] | None = None) -> None:
    argv = sys.argv[1:] if argv is None else list(argv)
    parser = build_parser()
    args = parser.parse_args(argv)
    args.argv = argv
    if getattr(args, "episodes", 1) < 1:
        parser.error("--episodes must be positive")
    if getattr(args, "checkpoint", None) and not Path(args.checkpoint).is_file():
        parser.error(f"no checkpoint file {args.checkpoint!r}")
    cluster.use_scheduler(getattr(args, "scheduler", None), parser.prog)
    try:
        if getattr(args, "data", None) is not None:
            from minipusht import data

            data.resolve(args.data)
        cli.guard(args.func, args)  # Ctrl-C, SIGTERM, a busy --out: one line, exit 130/143/2
    except (FileNotFoundError, ValueError) as err:
        # Bad user input reported below the command line: a missing dataset, a checksum that
        # does not match, an objective option out of range (the message lists valid choices),
        # an unreadable file (the message names it and the fix): one line, exit 2.
        print(f"python -m minipusht {args.command}: error: {err}", file=sys.stderr)
        raise SystemExit(2) from None
    except cluster.TasksFailed as err:  # the others' results are kept: a rerun does the rest
        print(f"python -m minipusht {args.command}: error: {err}", file=sys.stderr)
        raise SystemExit(1) from None


if __name__ == "__main__":
    main(sys.argv[1:])
