"""Claim P5: dataset quality. Regression, flow and MIP on 200 demonstrations of each expert
style (deterministic, multimodal, noisy, delayed; ``minipusht/expert.py``).

    python -m minipusht quality
    python -m minipusht quality --out minipusht/results   # the committed results (seed 0)

Each policy keeps the P1 defaults but for its data, on the P1 evaluation states (``common``).
``quality_paired.csv`` (``paired``): the gaps to regression per style, what each degraded style
costs each objective, and whether it costs flow and MIP more than regression.
"""

from __future__ import annotations

from minipusht import report
from minipusht.policies import zoo
from minipusht.studies import Study, common

# The paper's appendix table, Tool-Hang success averaged over three architectures, (good data,
# worst data). Our deterministic expert is the good data; the noisy and delayed experts are our
# degraded ones (the multimodal expert is another style, not a worse one).
PAPER_TOOL_HANG = {"mip": (0.71, 0.59), "flow": (0.64, 0.49), "regression": (0.35, 0.38)}
PAPER = {
    f"{o} {style}": pair[0] if style == "deterministic" else pair[1]
    for o, pair in PAPER_TOOL_HANG.items()
    for style in ("deterministic", "noisy", "delayed")
}
GOOD = "deterministic"


def needs(seed: int) -> list[zoo.Entry]:
    return [zoo.entry(o, seed, d) for d in zoo.QUALITY_DATA.values() for o in zoo.CORE]


def key(e: zoo.Entry) -> dict:
    style = {v: k for k, v in zoo.QUALITY_DATA.items()}[e.dataset]
    return {"label": f"{e.config.objective} {style}", "objective": e.config.objective,
            "style": style}  # fmt: skip


def run(*, seeds, jobs, episodes, out_dir, progress):
    out_dir = common.out_dir("quality", out_dir)
    entries = [e for s in seeds for e in needs(s)]
    rows = common.evaluate_entries(entries, jobs, episodes, progress, key)
    summary = common.write_tables("quality", rows, out_dir, ("label",))
    summary = [s | {"paper_tool_hang_success": PAPER.get(s["label"], "")} for s in summary]
    report.write_csv(out_dir / "quality.csv", summary)
    report.write_csv(out_dir / "quality_paired.csv", paired(rows))
    common.outcome_bars(
        summary, rows, "label", out_dir / "quality.png", "expert style (200 demos each)", PAPER,
        "paper, Tool-Hang: good data (at deterministic), worst (at noisy, delayed)",
    )  # fmt: skip
    return rows


def paired(rows: list[dict]) -> list[dict]:
    """Paired by seed, score and success: flow and MIP minus regression on each style; each
    objective on each style minus itself on the good data (what the style costs it); and that
    cost minus regression's cost (do generative policies lose more as quality falls?)."""
    out = []
    styles = list(dict.fromkeys(r["style"] for r in rows))
    objectives = list(dict.fromkeys(r["objective"] for r in rows))
    for value in ("score", "success"):
        measured = {(r["objective"], r["style"], r["seed"]): float(r[value]) for r in rows}
        for style in styles:
            mine = [r for r in rows if r["style"] == style]
            gaps = report.paired_differences(mine, "regression", value, by="objective")
            out += [d | {"comparison": "minus regression", "style": style} for d in gaps]
        for o in objectives:
            mine = [r for r in rows if r["objective"] == o]
            out += [d | {"comparison": f"minus {GOOD} data", "objective": o}
                    for d in report.paired_differences(mine, GOOD, value, by="style")]  # fmt: skip
        for style in (s for s in styles if s != GOOD):
            cost = [{"objective": o, "seed": seed, "cost": v - measured[o, GOOD, seed]}
                    for (o, st, seed), v in measured.items()
                    if st == style and (o, GOOD, seed) in measured]  # fmt: skip
            more = report.paired_differences(cost, "regression", "cost", by="objective")
            out += [d | {"comparison": "cost minus regression's", "style": style, "of": value}
                    for d in more]  # fmt: skip
    return out


STUDY = Study(
    name="quality",
    summary="dataset quality (four expert styles)",
    claims=("P5",),
    paper=PAPER,
    needs=needs,
    run=run,
)
