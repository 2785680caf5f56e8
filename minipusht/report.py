"""Study results: mean ± std over seeds, the closed-loop columns of a row, bar charts and
figures (Agg backend), and where results go. CSV files and the ``run.txt`` record are
``toyexp.plumbing.records``' (re-exported here as ``write_csv``, ``read_csv``).
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from toyexp.plumbing import files, records
from toyexp.plumbing.records import read_csv, write_csv

__all__ = [
    "OUTPUTS_DIR",
    "RESULTS_DIR",
    "bars",
    "bootstrap_mean_interval",
    "errorbar_lines",
    "figure",
    "has_intervals",
    "interval_band",
    "interval_bars",
    "interval_legend_entry",
    "mean_std",
    "outcome",
    "paired_differences",
    "paper_marks",
    "read_csv",
    "save",
    "success_se",
    "wilson_interval",
    "with_intervals",
    "write_csv",
]

# The committed results (``minipusht/results/``): written only when named as ``--out``.
RESULTS_DIR = Path(__file__).resolve().parent / "results"
# Where a command writes unless told ``--out`` (gitignored): ``OUTPUTS_DIR / <command>``.
OUTPUTS_DIR = Path(__file__).resolve().parent.parent / "outputs" / "minipusht"


def mean_std(rows: list[dict], by: tuple[str, ...], values: tuple[str, ...]) -> list[dict]:
    """``records.mean_std`` to 4 digits (a one-seed group takes its ``<value>_se`` as std),
    with ``error`` saying which spread the std is, and the 95% intervals of ``with_intervals``
    where ``values`` hold the score and success of closed-loop rows that record their
    ``episodes``."""
    out = records.mean_std(rows, by, values, digits=4)
    for summary in out:
        several = summary["n"] > 1
        summary["error"] = "std over seeds" if several else "s.e. over episodes (1 seed)"
    closed_loop = {"score", "success"} <= set(values) and all("episodes" in r for r in rows)
    return with_intervals(out, rows, by) if closed_loop and rows else out


def bootstrap_mean_interval(
    values, level: float = 0.95, resamples: int = 10_000, seed: int = 0
) -> tuple[float, float]:
    """Percentile bootstrap interval of the mean of ``values`` (one per seed): ``resamples``
    resamples with replacement, drawn from ``numpy.random.default_rng(seed)``. With three seeds
    it cannot be wider than their range; ``paired_differences``' t interval is the comparison
    that sentences rest on. NaNs with fewer than two values."""
    x = np.asarray(values, dtype=float)
    if len(x) < 2:
        return float("nan"), float("nan")
    rng = np.random.default_rng(seed)
    means = x[rng.integers(0, len(x), (resamples, len(x)))].mean(axis=1)
    low, high = np.quantile(means, [(1 - level) / 2, (1 + level) / 2])
    return float(low), float(high)


def wilson_interval(successes: int, trials: int, level: float = 0.95) -> tuple[float, float]:
    """Wilson score interval of a success rate of ``successes`` out of ``trials`` episodes."""
    from scipy import stats

    z = float(stats.norm.ppf((1 + level) / 2))
    p = successes / trials
    centre = (p + z * z / (2 * trials)) / (1 + z * z / trials)
    half = z * np.sqrt(p * (1 - p) / trials + z * z / (4 * trials**2)) / (1 + z * z / trials)
    return float(centre - half), float(centre + half)


def with_intervals(summary: list[dict], rows: list[dict], by: tuple[str, ...]) -> list[dict]:
    """``summary`` (``mean_std`` of ``rows`` over ``by``) with 95% intervals: ``score_ci_low``
    / ``score_ci_high`` (bootstrap over the group's seeds) and ``success_ci_low`` /
    ``success_ci_high`` (Wilson, the group's episodes pooled over seeds; rows need
    ``episodes``)."""
    out = []
    for s in summary:
        members = [r for r in rows if all(str(r[k]) == str(s[k]) for k in by)]
        low, high = bootstrap_mean_interval([float(r["score"]) for r in members])
        trials = sum(int(r["episodes"]) for r in members)
        wins = sum(round(float(r["success"]) * int(r["episodes"])) for r in members)
        s_low, s_high = wilson_interval(wins, trials)
        ci = {"score_ci_low": low, "score_ci_high": high,
              "success_ci_low": s_low, "success_ci_high": s_high}  # fmt: skip
        out.append(s | {k: round(v, 4) for k, v in ci.items()})
    return out


def paired_differences(
    rows: list[dict], baseline: str, value: str = "score", by: str = "objective",
    pair: str = "seed", level: float = 0.95, lower_is_better: bool = False,
) -> list[dict]:  # fmt: skip
    """Each group of ``by`` minus ``baseline``, paired on ``pair`` (the same seed, evaluated on
    the same initial states): per group, ``value``, the number of pairs, the mean difference
    ``diff`` and its two-sided ``level`` Student-t interval over the pairs, and a verdict:
    "better" or "worse" only when the interval excludes 0, else "level" (with one pair: no
    interval). ``lower_is_better`` for errors: a negative difference is then "better"."""
    from scipy import stats

    base = {r[pair]: float(r[value]) for r in rows if r[by] == baseline}
    out = []
    for group in dict.fromkeys(r[by] for r in rows if r[by] != baseline):
        d = np.array(
            [float(r[value]) - base[r[pair]] for r in rows if r[by] == group and r[pair] in base]
        )
        if len(d) == 0:
            continue
        row = {by: group, "baseline": baseline, "value": value, "pairs": len(d), "diff": d.mean()}
        if len(d) > 1:
            half = stats.t.ppf((1 + level) / 2, len(d) - 1) * d.std(ddof=1) / np.sqrt(len(d))
            low, high = d.mean() - half, d.mean() + half
            up, down = ("worse", "better") if lower_is_better else ("better", "worse")
            verdict = up if low > 0 else down if high < 0 else "level"
        else:
            low = high = float("nan")
            verdict = "one pair: no interval"
        row |= {"low": low, "high": high, "verdict": verdict}
        out.append({k: round(float(v), 4) if isinstance(v, float) else v for k, v in row.items()})
    return out


def success_se(success: float, episodes: int) -> float:
    """Binomial standard error of a success rate measured over ``episodes`` episodes."""
    return round(float(np.sqrt(success * (1 - success) / episodes)), 4)


def outcome(result: dict, episodes: int) -> dict:
    """The closed-loop columns of a study row from ``evaluation.evaluate``'s result."""
    success = result["success"]
    return {
        "success": success,
        "success_se": success_se(success, episodes),
        "score": round(result["score"], 4),
        "episodes": episodes,
    }


def figure(*args, **kwargs):
    """``plt.subplots`` on the Agg backend (scripts write files; notebooks load them)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    return plt.subplots(*args, **kwargs)


def save(fig, path: Path, dpi: int = 110) -> None:
    import matplotlib.pyplot as plt

    path.parent.mkdir(parents=True, exist_ok=True)
    fig.tight_layout()
    files.save_figure(fig, path, dpi=dpi)
    plt.close(fig)
    print(f"wrote {path}")


def has_intervals(summary: list[dict], value: str) -> bool:
    """Whether every row of ``summary`` carries a 95% interval of ``value`` over several seeds."""
    return bool(summary) and all(f"{value}_ci_low" in s and s.get("n", 1) > 1 for s in summary)


def interval_bars(ax, x, summary: list[dict], value: str, color="#1f3b57") -> bool:
    """The 95% intervals of ``value`` as translucent bands at the positions ``x`` (one per row
    of ``summary``), when the rows carry them (``has_intervals``); returns whether it drew."""
    if not has_intervals(summary, value):
        return False
    low = [s[f"{value}_ci_low"] for s in summary]
    high = [s[f"{value}_ci_high"] for s in summary]
    ax.vlines(x, low, high, color=color, lw=6, alpha=0.3, zorder=3)
    return True


def interval_band(ax, xs, summary: list[dict], value: str, color) -> bool:
    """The 95% interval of ``value`` shaded under a line through ``xs`` (one per row of
    ``summary``), when the rows carry it (``has_intervals``); returns whether it drew."""
    if not has_intervals(summary, value):
        return False
    low = [s[f"{value}_ci_low"] for s in summary]
    high = [s[f"{value}_ci_high"] for s in summary]
    ax.fill_between(xs, low, high, color=color, alpha=0.15)
    return True


def interval_legend_entry(ax) -> None:
    """A "95% interval" legend entry for the bands ``interval_band`` shades."""
    ax.fill_between([], [], [], color="grey", alpha=0.15, label="95% interval")


def errorbar_lines(ax, summary: list[dict], x: str, value: str, by: str, groups) -> dict:
    """One mean ± std line of ``value`` against ``x`` per group of ``by`` (``mean_std`` rows),
    over its shaded 95% interval where the rows carry one (``has_intervals``; the legend names
    it); returns each group's line colour."""
    colors, shaded = {}, False
    for group in groups:
        mine = [s for s in summary if s[by] == group]
        xs = [s[x] for s in mine]
        bars = ax.errorbar(
            xs,
            [s[f"{value}_mean"] for s in mine],
            [s[f"{value}_std"] for s in mine],
            fmt="-o",
            ms=4,
            capsize=2,
            label=group,
        )
        colors[group] = bars.lines[0].get_color()
        shaded = interval_band(ax, xs, mine, value, colors[group]) or shaded
    if shaded:
        interval_legend_entry(ax)
    return colors


def paper_marks(ax, marks: list[tuple[float, float]], label: str | None, color="tab:red") -> None:
    """The paper's numbers beside ours: hollow circles at ``marks`` (x, y), red unless told
    ``color``, one legend entry ``label`` (which names the paper's task; None: no entry)."""
    ax.plot(*zip(*marks, strict=True), "o", mfc="white", mec=color, ms=7, label=label)


def bars(
    ax, labels: list[str], summary: list[dict], value: str, rows=None, key=None, width=0.8
) -> None:
    """Bar chart of ``summary[value_mean] ± value_std`` with one dot per row of ``rows`` whose
    ``key`` equals the label (the seeds behind each bar), and the 95% interval as a shaded band
    where the summary carries one (``interval_bars``; the x label says so); ``width`` leaves room
    beside narrower bars for marks such as the paper's ranges."""
    x = np.arange(len(labels))
    means = [s[f"{value}_mean"] for s in summary]
    stds = [s[f"{value}_std"] for s in summary]
    ax.bar(x, means, width, yerr=stds, capsize=3, color="#8fb3d9", edgecolor="#33577a")
    if interval_bars(ax, x, summary, value):
        ax.set_xlabel("caps: ± std over seeds; dark band: 95% interval", fontsize=7)
    if rows is not None:
        for i, label in enumerate(labels):
            ys = [float(r[value]) for r in rows if r[key] == label]
            ax.plot(np.full(len(ys), i), ys, "k.", ms=4)
    if len(labels) > 8:  # many bars: slanted labels, one line each
        ax.set_xticks(x, labels, fontsize=7, rotation=35, ha="right")
    else:
        ax.set_xticks(x, [lab.replace("_", "\n").replace(" ", "\n") for lab in labels], fontsize=7)
    ax.grid(axis="y", alpha=0.3)
