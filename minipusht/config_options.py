"""The ``python -m minipusht train`` options: one ``--field`` per ``TrainConfig`` field, and
the config they name (moved out of ``__main__`` to keep each module short)."""

from __future__ import annotations

import argparse


def train_config(args: argparse.Namespace):
    """The ``TrainConfig`` of ``train``'s options: ``--preset``'s values, then every field given;
    ``ValueError`` (listing the valid ones) for a variant the objective does not have."""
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


def add_config_options(p: argparse.ArgumentParser) -> None:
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
        "precision": "training arithmetic (bf16: bfloat16 autocast; minipusht.bench times both)",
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
