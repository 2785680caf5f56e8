"""Claims C1 and C3 (Section 4.2): the ablation ladder of objectives and variants.

    python -m minipusht variants                 # TSD, MIP-NoSup, MIP-Dagger, RR, SF, MIP-Obs, ...
    python -m minipusht variants --seeds 0 1 2 --out minipusht/results   # the committed results

P1's five objectives and the seven variants of ``zoo.VARIANTS``, each with the P1 defaults
otherwise, on the P1 evaluation states (``common``); straight flow at NFE 1, 3 and 9.
``variants_paired.csv``, paired by seed (``BASELINES``): each policy minus MIP and minus
regression (claim C1's two anchors), and each noised-observation variant minus the variant it
moves the noise of (claim C3).
"""

from __future__ import annotations

from minipusht import report
from minipusht.policies import zoo
from minipusht.studies import Study, common

# Tool-Hang success as printed (claim C1's table, averaged over 5 checkpoints and 3 architectures;
# the paper's precise task, not Push-T): drawn on the success panel, tabled beside ours.
PAPER = {
    "tsd": 0.80,
    "mip": 0.80,
    "mip_nosup[printed]": 0.42,
    "mip_dagger": 0.64,
    "residual_regression": 0.54,
    "straight_flow NFE 1": 0.54,
    "straight_flow NFE 3": 0.55,
    "straight_flow NFE 9": 0.52,
    # claim C3's table (Chi's U-Net, the architecture nearest ours; Tool-Hang): 0.00 at best
    # and on average for both noised-observation variants
    "mip_obs": 0.0,
    "mip_dagger_obs": 0.0,
}

# (baseline, the labels compared with it) of ``variants_paired.csv``; None: every other label.
BASELINES = (
    ("mip", None),
    ("regression", None),
    ("mip_dagger", ("mip_dagger_obs",)),
)


def needs(seed: int) -> list[zoo.Entry]:
    return [zoo.entry(o, seed) for o in zoo.P1_OBJECTIVES] + [
        zoo.entry(o, seed, variant=v) for o, v in zoo.VARIANTS
    ]


def evals(e: zoo.Entry) -> list[tuple[dict, dict]]:
    """Straight flow at NFE 1, 3 and 9; every other policy once."""
    if e.config.objective == "straight_flow":
        return [({"nfe": n}, {"nfe": n}) for n in (1, 3, 9)]
    return [({"nfe": ""}, {})]


def run(*, seeds, jobs, episodes, out_dir, progress):
    out_dir = common.out_dir("variants", out_dir)
    entries = [e for s in seeds for e in needs(s)]
    rows = common.evaluate_entries(entries, jobs, episodes, progress, common.method_key, evals)
    report.write_csv(out_dir / "variants_runs.csv", rows)
    for r in rows:
        r["label"] = r["method"] + (f" NFE {r['nfe']}" if r["nfe"] != "" else "")
    summary = report.mean_std(rows, ("label",), ("score", "success"))
    for s in summary:
        s["paper_tool_hang_success"] = PAPER.get(s["label"], "")
    report.write_csv(out_dir / "variants.csv", summary)
    report.write_csv(out_dir / "variants_paired.csv", paired(rows))
    common.outcome_bars(
        summary, rows, "label", out_dir / "variants.png", "objectives and variants", PAPER
    )
    return rows


def paired(rows: list[dict]) -> list[dict]:
    """Score and success differences, paired by seed, for every (baseline, labels) of
    ``BASELINES`` (MIP-Obs against MIP is among the "minus MIP" rows)."""
    out = []
    for baseline, labels in BASELINES:
        mine = [r for r in rows if labels is None or r["label"] in (baseline, *labels)]
        out += common.paired_rows(mine, baseline, "label")
    return out


STUDY = Study(
    name="variants",
    summary="TSD, MIP variants, RR, SF",
    claims=("C1", "C3"),
    paper=PAPER,
    needs=needs,
    run=run,
)
