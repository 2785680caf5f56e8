"""Command line: ``python -m minipusht --help`` lists the commands: data and policies
(``collect``, ``expert``, ``train``, ``eval``, ``zoo``) and one command per study
(``p1``, ``lipschitz``, ``mean_action``, ... ``precision``)."""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

from minipusht.expert import STYLES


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
    import torch

    if args.threads:
        torch.set_num_threads(args.threads)


def _train_config(args: argparse.Namespace):
    from minipusht.policy import TrainConfig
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
    given = {f: getattr(args, f) for f in TrainConfig.__dataclass_fields__}
    return TrainConfig(**{f: v for f, v in given.items() if v is not None})


def _add_config_options(p: argparse.ArgumentParser) -> None:
    """One ``--field`` per ``TrainConfig`` field (default: the field's default), so that every
    config ``load_policy`` can name can be trained from the command line."""
    from dataclasses import fields

    from minipusht.policy import ACTION_FRAMES, ARCHS, OBS_FEATURES, TrainConfig
    from toyexp.objectives import OBJECTIVES
    from toyexp.objectives.flow import TIME_SAMPLINGS
    from toyexp.train import LR_SCHEDULES, PRECISIONS

    choices = {
        "objective": list(OBJECTIVES),
        "loss": ["l2", "l1"],
        "obs": list(OBS_FEATURES),
        "cond": ["film", "concat"],
        "action_frame": list(ACTION_FRAMES),
        "labels": ["actions", "intended"],
        "lr_schedule": list(LR_SCHEDULES),
        "arch": list(ARCHS),
        "time_sampling": list(TIME_SAMPLINGS),
        "precision": list(PRECISIONS),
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
    from minipusht.train_eval import train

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
    from minipusht.p1 import rollout_gif
    from minipusht.train_eval import evaluate, load_checkpoint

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
        from minipusht.train_eval import open_loop_error

        err = open_loop_error(policy, args.data, seed=args.seed, nfe=args.nfe, noise=args.noise)
        picks = ", ".join(f"{k}: {err[k]:.1f}" for k in sorted({0, 3, 7, len(err) - 1}))
        print(f"open-loop error on 4000 demonstration steps, px by chunk index: {picks}")


def _p1(args: argparse.Namespace) -> None:
    from minipusht import report
    from minipusht.p1 import run

    _threads(args)
    run(
        seeds=tuple(args.seeds),
        episodes=args.episodes,
        dataset=args.data,
        steps=args.steps,
        ship=args.ship,
        jobs=args.jobs,
        progress=not args.quiet,
        out_dir=Path(args.out) if args.out else report.OUTPUTS_DIR / "p1",
    )


# Study name -> (module, function, claim IDs and a one-line summary).
STUDIES = {
    "lipschitz": ("lipschitz", "run", "E3: policy Lipschitz constants at critical states"),
    "mean_action": ("multimodality", "mean_action", "M1: flow at z = 0, z ~ N, mean over 64 z"),
    "deterministic": ("multimodality", "deterministic", "M2: z = 0 relabelling; data styles"),
    "clusters": ("multimodality", "clusters", "M3: flow samples and MC Q at critical states"),
    "diversity": ("multimodality", "diversity", "D1: which way rollouts go around the T"),
    "off_manifold": ("manifold", "off_manifold", "A1/A2: off-manifold norm, validation MSE"),
    "stabilise": ("manifold", "stabilise", "A4: perturbed first pass, RR vs MIP vs TSD"),
    "nfe": ("nfe", "run", "C2/A2/P2: function evaluations"),
    "variants": ("ablations", "variants", "C1/C3: TSD, MIP variants, RR, SF"),
    "loss": ("ablations", "loss", "C4: L1 vs L2"),
    "knn": ("ablations", "knn", "P3: VINN-style nearest-neighbour policy"),
    "chunk": ("ablations", "chunk", "P4: chunk length 1, 8, 16, 32"),
    "quality": ("ablations", "quality", "P5: dataset quality (four expert styles)"),
    "precision": ("ablations", "precision", "C1/C2 at a high-precision success threshold"),
}


def _study(args: argparse.Namespace) -> None:
    import importlib

    _threads(args)
    module, function, _ = STUDIES[args.command]
    run = getattr(importlib.import_module(f"minipusht.{module}"), function)
    start = time.perf_counter()
    run(seeds=tuple(args.seeds), jobs=args.jobs, episodes=args.episodes, progress=not args.quiet)
    print(f"{args.command}: {time.perf_counter() - start:.0f} s")


def _recipe(args: argparse.Namespace) -> None:
    from minipusht import recipe, report

    if args.table:
        path = Path(args.out or report.OUTPUTS_DIR / "recipe") / "recipe_runs.csv"
        if not path.exists():
            raise FileNotFoundError(f"no recipe results at {path}")
        print(recipe.table(report.read_csv(path)))
        return
    start = time.perf_counter()
    recipe.run(
        args.knobs, tuple(args.objectives), tuple(args.seeds), args.jobs, args.out, args.settings
    )
    print(f"recipe: {time.perf_counter() - start:.0f} s")


def _zoo(args: argparse.Namespace) -> None:
    from minipusht import zoo

    studies = args.study or list(zoo.STUDIES)
    entries = list(dict.fromkeys(e for s in studies for e in zoo.needs(s, tuple(args.seeds))))
    if args.list:
        for e in entries:
            print(f"{'cached ' if zoo.is_cached(e) else 'missing'}  {e.label}")
        return
    _threads(args)
    zoo.prepare(entries, args.jobs, progress=not args.quiet)
    print(f"all {len(entries)} policies of {', '.join(studies)} are trained")


def _add_run_options(p: argparse.ArgumentParser) -> None:
    """``--threads`` and ``--quiet``, shared by the commands that train or evaluate policies."""
    p.add_argument("--threads", type=int, default=None, help="torch threads")
    p.add_argument("--quiet", action="store_true", help="no progress bars")


def main(argv: list[str] | None = None) -> None:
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

    from minipusht.train_eval import DEFAULT_DATA

    p = sub.add_parser(
        "train",
        help="train a chunked policy (cached under .cache/minipusht/)",
        description="Train one objective on a demonstration dataset. Checkpoints are cached by "
        "(config, dataset checksum, seed): an identical request loads instead of retraining.",
    )
    _add_config_options(p)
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
        "p1",
        help="claim P1: regression, flow, MIP, straight flow, residual regression x 3 seeds",
        description="Train (or load) and evaluate the five objectives over three seeds; write "
        "CSV, bar chart, filmstrip and GIF to --out (the committed results: --out "
        "minipusht/results).",
    )
    p.add_argument("--out", default=None, help="results folder (default: outputs/minipusht/p1)")
    p.add_argument("--seeds", type=int, nargs="+", default=[0, 1, 2])
    p.add_argument("--episodes", type=int, default=100)
    p.add_argument("--data", default=DEFAULT_DATA)
    p.add_argument("--steps", type=int, default=None, help="override TrainConfig.steps")
    p.add_argument(
        "--ship",
        action="store_true",
        help="copy every checkpoint (float16) to minipusht/checkpoints/",
    )
    p.add_argument("--jobs", type=int, default=1, help="policies trained at once (processes)")
    _add_run_options(p)
    p.set_defaults(func=_p1)

    from minipusht import recipe

    p = sub.add_parser(
        "recipe",
        help="the training-recipe search: score against training time, one knob at a time",
        description="Train every (knob, setting, objective) of the recipe search that is not "
        "yet in OUT/recipe_runs.csv, with a learning curve of closed-loop score; write "
        "recipe_runs.csv, recipe.csv and recipe.png to --out (default outputs/minipusht/recipe; "
        "the committed search is minipusht/results).",
    )
    p.add_argument("--knobs", nargs="+", choices=list(recipe.KNOBS), default=None)
    p.add_argument("--settings", nargs="+", default=None, help="only these settings' labels")
    p.add_argument("--objectives", nargs="+", choices=recipe.OBJECTIVES, default=recipe.OBJECTIVES)
    p.add_argument("--seeds", type=int, nargs="+", default=[0])
    p.add_argument("--jobs", type=int, default=2, help="runs trained at once (processes)")
    p.add_argument("--out", default=None, help="results folder")
    p.add_argument(
        "--table", action="store_true", help="only print OUT's results as a markdown table"
    )
    p.set_defaults(func=_recipe)

    from minipusht.zoo import STUDIES as NEEDS

    p = sub.add_parser(
        "zoo",
        help="train (or list) the policies the studies use",
        description="Every (objective, variant, loss, dataset, chunk, seed) the studies "
        "evaluate, trained once into the checkpoint cache; resumable.",
    )
    p.add_argument("--study", nargs="+", choices=list(NEEDS), default=None, help="default: all")
    p.add_argument("--seeds", type=int, nargs="+", default=[0])
    p.add_argument("--jobs", type=int, default=2, help="policies trained at once (processes)")
    p.add_argument("--list", action="store_true", help="only list them, cached or missing")
    _add_run_options(p)
    p.set_defaults(func=_zoo)

    for name, (_, _, summary) in STUDIES.items():
        p = sub.add_parser(
            name,
            help=summary,
            description=f"{summary}. Trains missing policies through the zoo, evaluates, and "
            f"writes minipusht/results/{name}*.csv and {name}*.png.",
        )
        p.add_argument("--seeds", type=int, nargs="+", default=[0], help="training seeds (0 ships)")
        p.add_argument("--episodes", type=int, default=100, help="closed-loop episodes")
        p.add_argument(
            "--jobs", type=int, default=2, help="policies trained at once (processes; 2 cores)"
        )
        _add_run_options(p)
        p.set_defaults(func=_study)

    args = parser.parse_args(argv)
    if getattr(args, "episodes", 1) < 1:
        parser.error("--episodes must be positive")
    if getattr(args, "checkpoint", None) and not Path(args.checkpoint).is_file():
        parser.error(f"no checkpoint file {args.checkpoint!r}")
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
