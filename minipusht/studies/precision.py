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
from minipusht.studies import Study, common, variants

PAPER = variants.PAPER  # Tool-Hang success, the paper's precise task
THRESHOLDS = (0.95, 0.98)
needs = variants.needs


def evals(e) -> list[tuple[dict, dict]]:
    """Every policy at each threshold of ``THRESHOLDS``."""
    return [({"threshold": t}, {"env_kwargs": {"success_threshold": t}}) for t in THRESHOLDS]


def run(*, seeds, jobs, episodes, out_dir, progress):
    """The variants' policies on Push-T with a stricter success threshold (the episode runs on
    until coverage exceeds it; the standard task is unchanged at 0.95)."""
    out_dir = common.out_dir("precision", out_dir)
    entries = [e for s in seeds for e in needs(s)]
    rows = common.evaluate_entries(entries, jobs, episodes, progress, common.method_key, evals)
    summary = common.write_tables("precision", rows, out_dir, ("method", "threshold"))
    paired = []
    for t in THRESHOLDS:  # each policy minus MIP at each threshold, paired by seed
        mine = [r for r in rows if r["threshold"] == t]
        paired += common.paired_rows(mine, "mip", "method", ("success", "score"), threshold=t)
    report.write_csv(out_dir / "precision_paired.csv", paired)
    figure(summary, rows, out_dir / "precision.png")
    return rows


def figure(summary: list[dict], rows: list[dict], path) -> None:
    """Score and success per policy, the thresholds of ``THRESHOLDS`` side by side (mean ± std
    over seeds, one dot per seed, the 95% interval as a dark band); the paper's Tool-Hang
    success (another task, the precise one this study stands in for) as hollow red circles on
    the success panel."""
    methods = list(dict.fromkeys(r["method"] for r in rows))
    x = np.arange(len(methods))
    width = 0.8 / len(THRESHOLDS)
    fig, axes = report.figure(1, 2, figsize=(max(10, 1.1 * len(methods) + 3), 3.8))
    for ax, value in zip(axes, ("score", "success"), strict=True):
        for k, t in enumerate(THRESHOLDS):
            at = x + (k - (len(THRESHOLDS) - 1) / 2) * width
            mine = {s["method"]: s for s in summary if float(s["threshold"]) == t}
            means = [mine[m][f"{value}_mean"] for m in methods]
            stds = [mine[m][f"{value}_std"] for m in methods]
            ax.bar(at, means, width, yerr=stds, capsize=2, label=f"coverage > {t}")
            report.interval_bars(ax, at, [mine[m] for m in methods], value)
            for i, m in enumerate(methods):
                ys = [
                    float(r[value]) for r in rows if r["method"] == m and float(r["threshold"]) == t
                ]
                ax.plot(np.full(len(ys), at[i]), ys, "k.", ms=3)
        ax.set_xticks(x, methods, fontsize=7, rotation=35, ha="right")
        ax.set(ylim=(0, 1.05), title=f"{value} at the standard and a stricter threshold")
        ax.title.set_fontsize(9)
        ax.grid(axis="y", alpha=0.3)
    marks = [(i, PAPER[m]) for i, m in enumerate(methods) if m in PAPER]
    if marks:
        report.paper_marks(axes[1], marks, "paper (Tool-Hang success)")
    axes[1].legend(fontsize=7)
    report.save(fig, path)


STUDY = Study(
    name="precision",
    summary="the variants at a high-precision success threshold",
    claims=("C1", "C2"),
    paper=PAPER,
    needs=needs,
    run=run,
)
