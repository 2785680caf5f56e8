"""Claims C1 and C3 (Section 4.2): the ablation ladder of objectives and variants.

    python -m minipusht variants                 # TSD, MIP-NoSup, MIP-Dagger, RR, SF, MIP-Obs, ...
    python -m minipusht variants --seeds 0 1 2 --out minipusht/results   # the committed results

P1's five objectives and the seven variants of ``zoo.VARIANTS``, each with the P1 defaults
otherwise, on the P1 evaluation states (``common``); straight flow at NFE 1, 3 and 9.
"""

from __future__ import annotations

from minipusht import report
from minipusht.policies import zoo
from minipusht.studies import common

CLAIMS = ("C1", "C3")
SUMMARY = "TSD, MIP variants, RR, SF"
PAPER = {  # Tool-Hang success (claim C1)
    "tsd": 0.80,
    "mip": 0.80,
    "mip_nosup[printed]": 0.42,
    "mip_dagger": 0.64,
    "residual_regression": 0.54,
    "straight_flow": "0.54 / 0.55 / 0.52 (NFE 1/3/9)",
}


def needs(seed: int) -> list[zoo.Entry]:
    return [zoo.entry(o, seed) for o in zoo.P1_OBJECTIVES] + [
        zoo.entry(o, seed, variant=v) for o, v in zoo.VARIANTS
    ]


def evals(e: zoo.Entry) -> list[tuple[dict, dict]]:
    """Straight flow at NFE 1, 3 and 9; every other policy once."""
    if e.config.objective == "straight_flow":
        return [({"nfe": n}, {"nfe": n}) for n in (1, 3, 9)]
    return [({"nfe": ""}, {})]


def run(seeds=(0,), jobs=1, episodes=100, out_dir=None, progress=True):
    out_dir = common.out_dir("variants", out_dir)
    entries = [e for s in seeds for e in needs(s)]
    rows = common.evaluate_entries(entries, jobs, episodes, progress, common.method_key, evals)
    report.write_csv(out_dir / "variants_runs.csv", rows)
    for r in rows:
        r["label"] = r["method"] + (f" NFE {r['nfe']}" if r["nfe"] != "" else "")
    summary = report.mean_std(rows, ("label",), ("success", "score"))
    report.write_csv(out_dir / "variants.csv", summary)
    common.outcome_bars(
        summary, rows, "label", out_dir / "variants.png", "objectives and variants", PAPER
    )
    return rows
