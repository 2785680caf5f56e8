"""Claim P3: a nearest-neighbour (VINN-style) policy is far worse on precise tasks.

    python -m minipusht knn                          # ~2 min, no training
    python -m minipusht knn --out minipusht/results  # the committed results

``NearestNeighbourPolicy`` (k = 5) on the shipped 1000 demonstrations at every chunk length of
``zoo.HORIZONS``, executing half of each chunk, on the P1 evaluation states (``common``).
"""

from __future__ import annotations

from minipusht.policies import probe, zoo
from minipusht.policies.nearest_neighbour import NearestNeighbourPolicy
from minipusht.policies.training import DEFAULT_DATA
from minipusht.studies import common

CLAIMS = ("P3",)
SUMMARY = "VINN-style nearest-neighbour policy"
PAPER = {1: 0.00, 8: 0.04, 16: 0.12, 32: 0.02}  # Tool-Hang success by chunk length


def needs(seed: int) -> list[zoo.Entry]:
    return []  # no training: the demonstrations are the policy


def run(seeds=(0,), jobs=1, episodes=100, out_dir=None, progress=True):
    """No training: the policy is the shipped demonstrations; ``seeds`` is unused."""
    out_dir = common.out_dir("knn", out_dir)
    rows = []
    for horizon in zoo.HORIZONS:
        policy = NearestNeighbourPolicy(probe.Demos.of(DEFAULT_DATA, horizon=horizon))
        rows.append(
            {"method": "knn (k=5)", "horizon": horizon, "seed": ""}
            | common.closed_loop(policy, episodes)
        )
        print(rows[-1], flush=True)
    summary = common.write_tables("knn", rows, out_dir, ("method", "horizon"))
    common.horizon_lines(summary, out_dir / "knn.png", "nearest-neighbour policy", ["knn (k=5)"])
    return rows
