"""The loss reduction: ours against the authors' public code's, at the recipe's settings.

    python -m minipusht reduction
    python -m minipusht reduction --seeds 0 1 2 --out minipusht/results   # the committed results

Not a claim of the paper: a check of a convention the reproduction chose. Each objective's file
defines its loss as the paper's equation writes it, the error summed over every action of the
chunk (``loss_reduction="sum"``); the authors' code sums over the action's own dimensions and
averages over the horizon, the same loss divided by H = 16 (``"horizon_mean"``, see
``toyexp.gcp.train``). The recipe trains with Adam and no gradient clipping, whose step does not see
a constant factor on the loss but through Adam's ``eps``, so the two should train alike; this
measures whether they do, for MIP (the paper's method), on the P1 evaluation states
(``common``). The ``"sum"`` policies are P1's own.

``reduction_paired.csv``: horizon_mean minus sum, paired by seed.
"""

from __future__ import annotations

from minipusht.policies import zoo
from minipusht.studies import Study, common

PAPER: dict = {}
OBJECTIVES = ("mip",)
REDUCTIONS = ("sum", "horizon_mean")


def needs(seed: int) -> list[zoo.Entry]:
    return [zoo.entry(o, seed, loss_reduction=r) for o in OBJECTIVES for r in REDUCTIONS]


def key(e: zoo.Entry) -> dict:
    c = e.config
    label = f"{c.objective} {c.loss_reduction}"
    return {"label": label, "objective": c.objective, "loss_reduction": c.loss_reduction}


def run(*, seeds, jobs, episodes, out_dir, progress):
    out_dir = common.out_dir("reduction", out_dir)
    entries = [e for s in seeds for e in needs(s)]
    rows = common.evaluate_entries(entries, jobs, episodes, progress, key)
    summary = common.write_tables("reduction", rows, out_dir, ("label",))
    (objective,) = OBJECTIVES
    common.write_paired(rows, f"{objective} sum", "label", out_dir / "reduction_paired.csv",
                        comparison="horizon_mean - sum")  # fmt: skip
    common.outcome_bars(summary, rows, "label", out_dir / "reduction.png", "Loss reduction")
    return rows


STUDY = Study(
    name="reduction",
    summary="our loss reduction vs the authors' (not a claim)",
    claims=(),
    paper=PAPER,
    needs=needs,
    run=run,
)
