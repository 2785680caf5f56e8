"""Claim P5: dataset quality. Regression, flow and MIP on 200 demonstrations of each expert
style (deterministic, multimodal, noisy, delayed; ``minipusht/expert.py``).

    python -m minipusht quality
    python -m minipusht quality --out minipusht/results   # the committed results (seed 0)

Each policy keeps the P1 defaults but for its data, on the P1 evaluation states (``common``).
"""

from __future__ import annotations

from minipusht.policies import zoo
from minipusht.studies import common

CLAIMS = ("P5",)
SUMMARY = "dataset quality (four expert styles)"
PAPER = {}  # qualitative: GCPs stay above regression as quality falls, though they lose more


def needs(seed: int) -> list[zoo.Entry]:
    return [zoo.entry(o, seed, d) for d in zoo.QUALITY_DATA.values() for o in zoo.CORE]


def key(e: zoo.Entry) -> dict:
    styles = {v: k for k, v in zoo.QUALITY_DATA.items()}
    return {"label": f"{e.config.objective} {styles[e.dataset]}"}


def run(seeds=(0,), jobs=1, episodes=100, out_dir=None, progress=True):
    out_dir = common.out_dir("quality", out_dir)
    entries = [e for s in seeds for e in needs(s)]
    rows = common.evaluate_entries(entries, jobs, episodes, progress, key)
    summary = common.write_tables("quality", rows, out_dir, ("label",))
    common.outcome_bars(
        summary, rows, "label", out_dir / "quality.png", "expert style (200 demos each)"
    )
    return rows
