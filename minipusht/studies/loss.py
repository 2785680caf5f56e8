"""Claim C4 (Section 4.2): an L1 training loss against L2, for regression, flow and MIP.

    python -m minipusht loss
    python -m minipusht loss --seeds 0 1 2 --out minipusht/results   # the committed results

Each policy keeps the P1 defaults but for its norm, on the P1 evaluation states (``common``).
``loss_paired.csv``: per objective L1 minus L2, and under each norm flow and MIP minus
regression, paired by seed.
"""

from __future__ import annotations

from minipusht import report
from minipusht.policies import zoo
from minipusht.studies import Study, common

# Qualitative in the main text (L1 helps regression on most architecture/task pairs; the
# ordering holds under both norms). The one pair the claim quotes is its exception: Chi's U-Net
# on Tool-Hang, regression success averaged over the last 5 checkpoints, L1 0.55 vs L2 0.59.
PAPER = {"regression L1": 0.55, "regression L2": 0.59}


def needs(seed: int) -> list[zoo.Entry]:
    return [zoo.entry(o, seed, loss=n) for o in zoo.CORE for n in ("l2", "l1")]


def key(e: zoo.Entry) -> dict:
    c = e.config
    return {"label": f"{c.objective} {c.loss.upper()}", "objective": c.objective, "loss": c.loss}


def run(*, seeds, jobs, episodes, out_dir, progress):
    out_dir = common.out_dir("loss", out_dir)
    entries = [e for s in seeds for e in needs(s)]
    rows = common.evaluate_entries(entries, jobs, episodes, progress, key)
    summary = common.write_tables("loss", rows, out_dir, ("label",))
    paired = []
    for o in zoo.CORE:  # what the norm does to each objective
        mine = [r for r in rows if r["objective"] == o]
        paired += common.paired_rows(mine, f"{o} L2", "label", comparison="L1 - L2")
    for n in ("L2", "L1"):  # the ordering under each norm
        mine = [r for r in rows if r["loss"] == n.lower()]
        paired += common.paired_rows(
            mine, f"regression {n}", "label", comparison=f"- regression {n}"
        )
    report.write_csv(out_dir / "loss_paired.csv", paired)
    common.outcome_bars(summary, rows, "label", out_dir / "loss.png", "L1 vs L2 training loss",
                        PAPER, "paper, Tool-Hang U-Net regression (its exception)")  # fmt: skip
    return rows


STUDY = Study(
    name="loss",
    summary="L1 vs L2",
    claims=("C4",),
    paper=PAPER,
    needs=needs,
    run=run,
)
