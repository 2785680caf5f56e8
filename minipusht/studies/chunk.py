"""Claim P4: chunk length matters more than the objective. Regression, flow and MIP with
chunks of 1, 8, 16 and 32 actions (``zoo.HORIZONS``), executing half of each.

    python -m minipusht chunk
    python -m minipusht chunk --out minipusht/results   # the committed results (seed 0)

Each policy keeps the P1 defaults but for its chunk length (and, for a single action, the
U-Net's levels: ``levels``), on the P1 evaluation states.
"""

from __future__ import annotations

from minipusht.policies import zoo
from minipusht.policies.chunk import TrainConfig
from minipusht.studies import common

CLAIMS = ("P4",)
SUMMARY = "chunk length 1, 8, 16, 32"
PAPER = {}  # qualitative: success moves more with the chunk length than with the objective


def levels(horizon: int) -> int:
    """The U-Net's levels for a chunk of ``horizon``: the default's, or as many halvings as
    ``horizon`` allows (0 for a single action), since each level halves the chunk."""
    return min(TrainConfig.depth, (horizon & -horizon).bit_length() - 1)


def needs(seed: int) -> list[zoo.Entry]:
    return [zoo.entry(o, seed, horizon=h, depth=levels(h)) for o in zoo.CORE for h in zoo.HORIZONS]


def key(e: zoo.Entry) -> dict:
    return {"method": e.config.objective, "horizon": e.config.horizon}


def run(seeds=(0,), jobs=1, episodes=100, out_dir=None, progress=True):
    out_dir = common.out_dir("chunk", out_dir)
    entries = [e for s in seeds for e in needs(s)]
    rows = common.evaluate_entries(entries, jobs, episodes, progress, key)
    summary = common.write_tables("chunk", rows, out_dir, ("method", "horizon"))
    common.horizon_lines(summary, out_dir / "chunk.png", "chunk length", zoo.CORE)
    return rows
