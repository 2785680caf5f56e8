"""The ``python -m minipusht train`` options: one ``--field`` per ``TrainConfig`` field, built
from the fields' metadata (``toyexp.plumbing.cli.add_dataclass_options``), and the config they
name."""

from __future__ import annotations

import argparse


def train_config(args: argparse.Namespace):
    """The ``TrainConfig`` of ``train``'s options: ``--preset``'s values, then every field given;
    ``ValueError`` (listing the valid ones) for a variant the objective does not have."""
    from minipusht.policies.chunk import PRESETS, TrainConfig
    from toyexp.gcp import objectives
    from toyexp.plumbing import cli

    given = cli.dataclass_values(args, TrainConfig)
    objective = given.get("objective", TrainConfig.objective)
    variants = objectives.declared(objectives.get(objective), "VARIANTS")
    if given.get("variant") is not None and given["variant"] not in variants:
        with_variants = [
            f"{name} ({', '.join(objectives.declared(objectives.get(name), 'VARIANTS'))})"
            for name in objectives.names()
            if objectives.declared(objectives.get(name), "VARIANTS")
        ]
        listing = "; ".join(with_variants)
        raise ValueError(f"{objective} has no variant {given['variant']!r}; variants: {listing}")
    preset = PRESETS[args.preset] if getattr(args, "preset", None) else {}
    return TrainConfig(**(preset | given))


def add_config_options(p: argparse.ArgumentParser) -> None:
    """One ``--field`` per ``TrainConfig`` field (default: the field's default), so that every
    config ``load_policy`` can name can be trained from the command line."""
    from minipusht.policies.chunk import TrainConfig
    from toyexp.plumbing import cli

    cli.add_dataclass_options(p, TrainConfig)
