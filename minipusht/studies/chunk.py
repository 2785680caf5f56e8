"""Claim P4: chunk length matters more than the objective. Regression, flow and MIP with
chunks of 1, 8, 16 and 32 actions (``zoo.HORIZONS``), executing half of each.

    python -m minipusht chunk
    python -m minipusht chunk --seeds 0 1 2 --out minipusht/results   # the committed results

Each policy keeps the P1 defaults but for its chunk length (and, for a single action, the
U-Net's levels: ``levels``), on the P1 evaluation states. ``chunk_paired.csv`` (``paired``)
holds, paired by seed: each chunk length minus the default 16 per objective, flow and MIP minus
regression and MIP minus flow per chunk length (the paper's "MIP outperforms flow with smaller
action chunk size and matches the performance of flow with larger action chunk size"), and the
claim itself, the spread over chunk lengths minus the spread over objectives (over every chunk
length, and again without the single action, whose policies fail).

The paper's chunk-length figure (its Tool-Hang and Transport ablation) is an empty image in the
source: it states no numbers, so the figure here has no paper marks.
"""

from __future__ import annotations

from minipusht import report
from minipusht.policies import zoo
from minipusht.policies.chunk import TrainConfig
from minipusht.studies import Study, common

PAPER = {}  # qualitative: success moves more with the chunk length than with the objective


def levels(horizon: int) -> int:
    """The U-Net's levels for a chunk of ``horizon``: the default's, or as many halvings as
    ``horizon`` allows (0 for a single action), since each level halves the chunk."""
    return min(TrainConfig.depth, (horizon & -horizon).bit_length() - 1)


def needs(seed: int) -> list[zoo.Entry]:
    return [zoo.entry(o, seed, horizon=h, depth=levels(h)) for o in zoo.CORE for h in zoo.HORIZONS]


def key(e: zoo.Entry) -> dict:
    return {"method": e.config.objective, "horizon": e.config.horizon}


def run(*, seeds, jobs, episodes, out_dir, progress):
    out_dir = common.out_dir("chunk", out_dir)
    entries = [e for s in seeds for e in needs(s)]
    rows = common.evaluate_entries(entries, jobs, episodes, progress, key)
    summary = common.write_tables("chunk", rows, out_dir, ("method", "horizon"))
    report.write_csv(out_dir / "chunk_paired.csv", paired(rows))
    common.horizon_lines(summary, out_dir / "chunk.png", "chunk length", zoo.CORE)
    return rows


def spread(values: list[float]) -> float:
    return max(values) - min(values)


def spreads(rows: list[dict], value: str = "score") -> list[dict]:
    """Per seed, the claim's two effect sizes: the spread over chunk lengths (max - min of
    ``value`` over the horizons, averaged over objectives) and the spread over objectives (max -
    min over objectives, averaged over horizons), as rows ``{"measure", "seed", value}``."""
    out = []
    for seed in dict.fromkeys(r["seed"] for r in rows):
        v = {(r["method"], r["horizon"]): float(r[value]) for r in rows if r["seed"] == seed}
        methods = list(dict.fromkeys(m for m, _ in v))
        horizons = list(dict.fromkeys(h for _, h in v))
        over_h = [spread([v[m, h] for h in horizons]) for m in methods]
        over_m = [spread([v[m, h] for m in methods]) for h in horizons]
        for measure, spread_values in (("chunk length", over_h), ("objective", over_m)):
            out.append({"measure": f"spread over {measure}", "seed": seed,
                        value: sum(spread_values) / len(spread_values)})  # fmt: skip
    return out


def paired(rows: list[dict], default: int = 16) -> list[dict]:
    """Paired by seed, score and success: each horizon minus ``default`` per objective, flow and
    MIP minus regression and MIP minus flow per horizon, and the spread over chunk lengths minus
    the spread over objectives (``spreads``: "better" means the chunk length matters more), over
    every horizon and over the horizons above 1."""
    rows = [r | {"horizon": str(r["horizon"])} for r in rows]
    out = []
    for value in ("score", "success"):
        for m in dict.fromkeys(r["method"] for r in rows):
            mine = [r for r in rows if r["method"] == m]
            diffs = report.paired_differences(mine, str(default), value, by="horizon")
            out += [d | {"comparison": f"minus chunk {default}", "method": m} for d in diffs]
        for h in dict.fromkeys(r["horizon"] for r in rows):
            mine = [r for r in rows if r["horizon"] == h]
            diffs = report.paired_differences(mine, "regression", value, by="method")
            out += [d | {"comparison": "minus regression", "horizon": h} for d in diffs]
            iterative = [r for r in mine if r["method"] in ("flow", "mip")]
            diffs = report.paired_differences(iterative, "flow", value, by="method")
            out += [d | {"comparison": "minus flow", "horizon": h} for d in diffs]
        # the claim on every chunk length, and without the single action (is it only chunk 1?)
        for label, mine in (
            ("", rows),
            (", chunks of 8 or more", [r for r in rows if r["horizon"] != "1"]),
        ):
            claim = report.paired_differences(
                spreads(mine, value), "spread over objective", value, by="measure"
            )
            comparison = f"chunk length spread minus objective spread{label}"
            out += [d | {"comparison": comparison} for d in claim]
    return out


STUDY = Study(
    name="chunk",
    summary="chunk length 1, 8, 16, 32",
    claims=("P4",),
    paper=PAPER,
    needs=needs,
    run=run,
)
