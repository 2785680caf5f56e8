"""Command line: ``python -m minipusht --help`` lists the commands: data and policies
(``collect``, ``expert``, ``train``, ``eval``, ``zoo``) and one command per study, built from
the one list of studies ``minipusht.studies.NAMES`` (``p1``, ``recipe``, ``lipschitz``, ...
``precision``)."""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

from minipusht import studies
from minipusht.expert import STYLES
from toyexp import cluster, records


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
    """``--threads`` for this process; ``--device`` for every training here and in the worker
    processes this command starts (``$TRAINING_DEVICE``, read by ``training.train``)."""
    import os

    import torch

    if args.threads:
        torch.set_num_threads(args.threads)
    if getattr(args, "device", None):
        from minipusht.policies.training import DEVICE_VARIABLE, training_device

        os.environ[DEVICE_VARIABLE] = str(training_device(args.device))


def _train_config(args: argparse.Namespace):
    from minipusht.policies.chunk import TrainConfig
    from toyexp import objectives

    objective = args.objective or TrainConfig.objective
    variants = getattr(objectives.get(objective), "VARIANTS", None)
    if args.variant is not None and args.variant not in (variants or ()):
        with_variants = [
            f"{name} ({', '.join(objectives.get(name).VARIANTS)})"
            for name in objectives.OBJECTIVES
            if hasattr(objectives.get(name), "VARIANTS")
        ]
        listing = "; ".join(with_variants)
        raise ValueError(f"{objective} has no variant {args.variant!r}; variants: {listing}")
    from minipusht.policies.chunk import PRESETS

    preset = PRESETS[args.preset] if getattr(args, "preset", None) else {}
    given = {f: getattr(args, f) for f in TrainConfig.__dataclass_fields__}
    return TrainConfig(**(preset | {f: v for f, v in given.items() if v is not None}))


def _add_config_options(p: argparse.ArgumentParser) -> None:
    """One ``--field`` per ``TrainConfig`` field (default: the field's default), so that every
    config ``load_policy`` can name can be trained from the command line."""
    from dataclasses import fields

    from minipusht.policies.chunk import ACTION_FRAMES, ARCHS, OBS_FEATURES, TrainConfig
    from toyexp import objectives
    from toyexp.objectives.flow import TIME_SAMPLINGS
    from toyexp.train import LOSS_REDUCTIONS, LR_SCHEDULES, PRECISIONS

    choices = {
        "loss": ["l2", "l1"],
        "obs": list(OBS_FEATURES),
        "cond": ["film", "concat"],
        "action_frame": list(ACTION_FRAMES),
        "labels": ["actions", "intended"],
        "lr_schedule": list(LR_SCHEDULES),
        "arch": list(ARCHS),
        "time_sampling": list(TIME_SAMPLINGS),
        "precision": list(PRECISIONS),
        "loss_reduction": list(LOSS_REDUCTIONS),
    }
    helps = {
        "variant": "objective variant (tsd, residual_regression: main|appendix; mip_nosup: "
        "printed|end_to_end)",
        "ema": "weight EMA decay (e.g. 0.999)",
        "obs": "observation features",
        "n_obs": "observations in the history",
        "horizon": "actions per predicted chunk",
        "hidden": "MLP width or U-Net base channels",
        "depth": "MLP residual blocks or U-Net levels",
        "cond": "MLP conditioning",
        "steps": "gradient steps",
        "labels": "training targets (intended: the noisy expert's noise-free actions)",
        "time_sampling": "flow's law of t in training",
        "ema_warmup": "ramp the EMA decay up as (1 + n) / (10 + n)",
        "warmup": "fraction of the steps spent warming the learning rate up",
        "lr_final": "decayed learning rate at the end, as a fraction of --lr",
        "loss_reduction": "sum: the error summed over the chunk (the paper's equations); "
        "horizon_mean: averaged over its horizon (the authors' code)",
        "loss_scale": "factor on the loss before the backward pass and any clipping",
        "precision": "training arithmetic (bf16: bfloat16 autocast, ~2.5x faster on AVX-512 BF16)",
    }
    for f in fields(TrainConfig):
        default = f.default
        if isinstance(default, bool):
            kind = lambda v: v.lower() in ("1", "true", "yes")  # noqa: E731
        elif isinstance(default, int):
            kind = int
        elif isinstance(default, float) or f.name in ("ema", "grad_clip"):
            kind = float
        elif f.name == "objective":
            kind = objectives.argument  # the paper's, or one file added to toyexp/objectives/
        else:
            kind = str
        p.add_argument(
            f"--{f.name.replace('_', '-')}",
            dest=f.name,
            type=kind,
            choices=choices.get(f.name),
            default=None,
            help=f"{helps.get(f.name, f.name.replace('_', ' '))} (default: {default})",
        )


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

    _threads(args)
    policy, meta = load_checkpoint(args.checkpoint)
    result = evaluate(
        policy,
        args.episodes,
        args.seed,
        n_action=args.n_action,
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
    """Run one study (its ``cli`` hook if it has one, else its ``run``), then record the
    command line, seeds, git commit and wall time in ``<command>_run.txt`` beside its
    results."""
    _threads(args)
    module = studies.get(args.command)
    start = time.perf_counter()
    if hasattr(module, "cli"):
        wrote = module.cli(args) is not False
    else:
        module.run(
            seeds=tuple(args.seeds),
            jobs=args.jobs,
            episodes=args.episodes,
            out_dir=args.out,
            progress=not args.quiet,
        )
        wrote = True
    wall = time.perf_counter() - start
    if wrote:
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

    names = args.study or studies.with_zoo()
    entries = list(dict.fromkeys(e for s in names for e in studies.needs(s, tuple(args.seeds))))
    if args.list:
        seconds = [zoo.train_seconds(e) for e in entries]
        for e, t in zip(entries, seconds, strict=True):
            print(
                f"missing            {e.label}"
                if t is None
                else f"cached  {t / 60:5.1f} min  {e.label}"
            )
        done = [t for t in seconds if t is not None]
        hours = sum(done) / 3600
        print(f"{len(done)} cached, {len(entries) - len(done)} missing; the cached ones record "
              f"{hours:.1f} h of training (each timed beside the jobs running then)")  # fmt: skip
        return
    _threads(args)
    zoo.prepare(entries, args.jobs, progress=not args.quiet)
    print(f"all {len(entries)} policies of {', '.join(names)} are trained")
    if args.ship:
        zoo.ship(entries)
        print(f"shipped in {zoo.SHIPPED_DIR} (float16)")


def _add_run_options(p: argparse.ArgumentParser) -> None:
    """``--threads`` and ``--quiet``, shared by the commands that train or evaluate policies."""
    p.add_argument("--threads", type=int, default=None, help="torch threads")
    p.add_argument("--quiet", action="store_true", help="no progress bars")
    p.add_argument(
        "--device",
        default=None,
        help="where policies train: cpu (default) or cuda where available; evaluation stays on "
        "the CPU",
    )
    cluster.add_scheduler_option(p)


def _add_study(sub, name: str) -> None:
    """The subcommand of study ``name``: every study's options, then its own."""
    import inspect

    module = studies.get(name)
    summary = studies.help_line(module)
    p = sub.add_parser(
        name,
        help=summary,
        description=getattr(module, "DESCRIPTION", None)
        or f"{summary}. Trains missing policies through the zoo, evaluates, and writes "
        f"{name}*.csv, {name}*.png and {name}_run.txt to --out (default outputs/minipusht/{name}; "
        "the committed results: --out minipusht/results).",
    )
    p.add_argument(
        "--out", default=None, help=f"results folder (default: outputs/minipusht/{name})"
    )
    p.add_argument(
        "--seeds", type=int, nargs="+", default=list(getattr(module, "SEEDS", (0,))),
        help="training seeds (seed 0's policies ship)",
    )  # fmt: skip
    p.add_argument(
        "--jobs", type=int, default=getattr(module, "JOBS", 2),
        help="policies trained at once (processes; 2 cores)",
    )  # fmt: skip
    if "episodes" in inspect.signature(module.run).parameters:
        p.add_argument("--episodes", type=int, default=100, help="closed-loop episodes")
    _add_run_options(p)
    if hasattr(module, "add_arguments"):
        module.add_arguments(p)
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
    p.add_argument("--seed", type=int, default=0, help="seeds resets and the expert")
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
    p.add_argument("--seed", type=int, default=0)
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
        "0.995, clip 10): ~40 hours on 2 CPU cores, for a GPU; flags given beside it win",
    )
    p.add_argument("--data", default=DEFAULT_DATA, help="dataset name in minipusht/data/ or a path")
    p.add_argument("--seed", type=int, default=0)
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
    p.add_argument("--seed", type=int, default=0, help="initial states and sampling noise")
    p.add_argument("--n-action", type=int, default=8, help="actions executed per chunk")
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
    p.add_argument("--seeds", type=int, nargs="+", default=[0])
    p.add_argument("--jobs", type=int, default=2, help="policies trained at once (processes)")
    p.add_argument("--list", action="store_true", help="only list them, cached or missing")
    p.add_argument(
        "--ship",
        action="store_true",
        help="copy their checkpoints into minipusht/checkpoints/ (at most 40 MB in all)",
    )
    _add_run_options(p)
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
    if getattr(args, "scheduler", None) and args.command in ("p1", "recipe"):
        parser.error(f"{args.command} trains inside its tasks: run it without --scheduler")
    cluster.use_scheduler(getattr(args, "scheduler", None), parser.prog)
    try:
        if getattr(args, "data", None) is not None:
            from minipusht import data

            data.resolve(args.data)
        args.func(args)
    except (FileNotFoundError, ValueError) as err:
        # Bad user input reported below the command line: a missing dataset, a checksum that
        # does not match, an objective option out of range (the message lists valid choices).
        parser.error(str(err))


if __name__ == "__main__":
    main(sys.argv[1:])
