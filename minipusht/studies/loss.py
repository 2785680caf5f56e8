"""Claim C4 (Section 4.2): an L1 training loss against L2, for regression, flow and MIP.

    python -m minipusht loss
    python -m minipusht loss --seeds 0 1 2 --out minipusht/results   # the committed results

Each policy keeps the P1 defaults but for its norm, on the P1 evaluation states (``common``).
"""

from __future__ import annotations

from minipusht.policies import zoo
from minipusht.studies import common

CLAIMS = ("C4",)
SUMMARY = "L1 vs L2"
PAPER = {}  # qualitative: L1 helps regression; the ordering holds under both norms


def needs(seed: int) -> list[zoo.Entry]:
    return [zoo.entry(o, seed, loss=n) for o in zoo.CORE for n in ("l2", "l1")]


def key(e: zoo.Entry) -> dict:
    return {"label": f"{e.config.objective} {e.config.loss.upper()}"}


def run(seeds=(0,), jobs=1, episodes=100, out_dir=None, progress=True):
    out_dir = common.out_dir("loss", out_dir)
    entries = [e for s in seeds for e in needs(s)]
    rows = common.evaluate_entries(entries, jobs, episodes, progress, key)
    summary = common.write_tables("loss", rows, out_dir, ("label",))
    common.outcome_bars(summary, rows, "label", out_dir / "loss.png", "L1 vs L2 training loss")
    return rows
