"""Claims C1/C2 at a high-precision Push-T: the variants' policies with a stricter success
threshold, where the paper's gap between objectives (Tool-Hang, a precise task) might open.

    python -m minipusht precision
    python -m minipusht precision --seeds 0 1 2 --out minipusht/results   # the committed results

The episode runs on until coverage exceeds the threshold (``THRESHOLDS``); the standard task is
unchanged at 0.95. Policies: those of the ``variants`` study. ``precision_paired.csv``: each
policy minus MIP at each threshold, paired by seed. The score (mean max reward) here is
``clip(coverage / threshold, 0, 1)``: at 0.98 it moves little, so success is this study's number.
"""

from __future__ import annotations

import numpy as np

from minipusht import report
from minipusht.studies import common, variants

CLAIMS = ("C1", "C2")
SUMMARY = "the variants at a high-precision success threshold"
PAPER = variants.PAPER  # Tool-Hang success, the paper's precise task
THRESHOLDS = (0.95, 0.98)
needs = variants.needs


def evals(e) -> list[tuple[dict, dict]]:
    """Every policy at each threshold of ``THRESHOLDS``."""
    return [({"threshold": t}, {"env_kwargs": {"success_threshold": t}}) for t in THRESHOLDS]


def run(seeds=(0,), jobs=1, episodes=100, out_dir=None, progress=True):
    """The variants' policies on Push-T with a stricter success threshold (the episode runs on
    until coverage exceeds it; the standard task is unchanged at 0.95)."""
    out_dir = common.out_dir("precision", out_dir)
    entries = [e for s in seeds for e in needs(s)]
    rows = common.evaluate_entries(entries, jobs, episodes, progress, common.method_key, evals)
    summary = common.write_tables("precision", rows, out_dir, ("method", "threshold"))
    paired = []
    for t in THRESHOLDS:  # each policy minus MIP at each threshold, paired by seed
        mine = [r for r in rows if r["threshold"] == t]
        paired += [d | {"threshold": t} for value in ("success", "score")
                   for d in report.paired_differences(mine, "mip", value, by="method")]  # fmt: skip
    report.write_csv(out_dir / "precision_paired.csv", paired)
    methods = list(dict.fromkeys(r["method"] for r in rows))
    fig, ax = report.figure(figsize=(max(8, 0.9 * len(methods) + 3), 3.6))
    width = 0.8 / len(THRESHOLDS)
    for k, t in enumerate(THRESHOLDS):
        mine = [s for s in summary if s["threshold"] == t]
        ax.bar(
            np.arange(len(mine)) + (k - 0.5) * width,
            [s["success_mean"] for s in mine],
            width,
            yerr=[s["success_std"] for s in mine],
            capsize=2,
            label=f"coverage > {t}",
        )
    ax.set_xticks(np.arange(len(methods)), [m.replace("_", "\n") for m in methods], fontsize=7)
    ax.set_title("success at the standard and a high-precision threshold", fontsize=9)
    ax.legend(fontsize=7)
    report.save(fig, out_dir / "precision.png")
    return rows
