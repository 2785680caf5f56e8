"""Summaries, plain-text tables and the steps figure of toy runs (``python -m toyexp``).

    rows = [row for result in results for row in result["rows"]]   # runner.run_job results
    print(table(summarize(rows), ("l2",), show=()))

``reference_rows`` adds what needs no training: the target itself and two chance levels.
"""

import math
from collections import defaultdict
from pathlib import Path

import torch

from . import tasks
from .plumbing import files, records
from .runner import task_data


def reference_rows(task: str, config: str, seeds) -> list[dict]:
    """Rows for predictions needing no training: ``ref:truth`` (the target itself),
    ``ref:zero`` (0 everywhere) and ``ref:gaussian`` (i.i.d. N(0, rms^2) with the target's
    rms, seeded per seed): the perfect score and two chance levels of every metric."""
    module, data = tasks.get(task), task_data(task, config)
    rms = data.eval_act.square().mean().sqrt()
    rows = []
    for seed in seeds:
        gen = torch.Generator().manual_seed(20_000 + seed)
        refs = {
            "ref:truth": data.eval_act,
            "ref:zero": torch.zeros_like(data.eval_act),
            "ref:gaussian": rms * torch.randn(data.eval_act.shape, generator=gen),
        }
        for label, pred in refs.items():
            rows.append(
                {
                    "task": task,
                    "config": config,
                    "objective": label,
                    "cond": "-",
                    "loss": "-",
                    "steps": 0,
                    "seed": seed,
                    **module.evaluate(pred, data),
                }
            )
    return rows


GROUP_KEYS = ("task", "config", "objective", "cond", "loss", "steps")


def summarize(rows: list[dict]) -> list[dict]:
    """Mean and standard deviation over seeds of every metric, one row per group of
    ``GROUP_KEYS``, in first-seen order (``records.mean_std``). Keys ``<metric>_mean``,
    ``<metric>_std``, ``n``."""
    return records.mean_std(rows, GROUP_KEYS, skip=("seed",))


def fmt(mean: float, std: float, n: int = 2) -> str:
    """``"0.0123 ± 0.0004"``, with fewer decimals for large values; the bare mean when it
    comes from ``n = 1`` seed (there is no spread to show)."""
    if math.isnan(mean):
        return "-"
    digits = 0 if abs(mean) >= 100 else 3 if abs(mean) >= 1 else 4
    if n < 2:
        return f"{mean:.{digits}f}"
    return f"{mean:.{digits}f} ± {std:.{digits}f}"


def table(summary: list[dict], metrics, show: tuple[str, ...]) -> str:
    """A plain-text table: one line per summary row, ``metrics`` as mean ± std columns (the
    bare value for a single seed, with ``(1 seed)`` in the header when no row has more);
    ``show`` lists the grouping keys that vary and so get their own column."""
    single = all(r.get("n", 2) < 2 for r in summary)
    head = ["objective (1 seed)" if single else "objective", *show, *metrics]
    lines = [
        [
            r["objective"],
            *(str(r[k]) for k in show),
            *(fmt(r[f"{m}_mean"], r[f"{m}_std"], r.get("n", 2)) for m in metrics),
        ]
        for r in summary
    ]
    widths = [max(len(x) for x in col) for col in zip(head, *lines, strict=True)]
    render = [
        "  ".join(
            x.ljust(w) if i == 0 else x.rjust(w)
            for i, (x, w) in enumerate(zip(line, widths, strict=True))
        )
        for line in [head, *lines]
    ]
    return "\n".join([render[0], "-" * len(render[0]), *render[1:]])


def plot_steps(summary: list[dict], metrics, title: str, path: Path):
    """Each metric (mean ± std over seeds) against training steps, one line per objective,
    conditioning and loss."""
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(1, len(metrics), figsize=(4.2 * len(metrics) + 2.6, 3.6))
    axes = [axes] if len(metrics) == 1 else list(axes)
    lines: dict[tuple, list[dict]] = defaultdict(list)
    for row in summary:
        if not row["objective"].startswith("ref:"):
            lines[(row["objective"], row["cond"], row["loss"])].append(row)
    one_setting = len({key[1:] for key in lines}) == 1
    for ax, metric in zip(axes, metrics, strict=True):
        for (objective, cond, loss), rows in lines.items():
            rows = sorted(rows, key=lambda r: r["steps"])
            ax.errorbar(
                [r["steps"] for r in rows],
                [r[f"{metric}_mean"] for r in rows],
                yerr=[r[f"{metric}_std"] for r in rows],
                marker="o",
                capsize=2,
                linestyle="-" if cond in ("film", "-") else "--",
                label=objective if one_setting else f"{objective} {cond} {loss}",
            )
        steps = sorted({r["steps"] for rows in lines.values() for r in rows})
        values = [r[f"{metric}_mean"] for rows in lines.values() for r in rows]
        values = [v for v in values if v > 0 and not math.isnan(v)]
        ax.set_xscale("log")
        ax.set_xticks(steps, [str(s) for s in steps])
        ax.xaxis.set_minor_locator(plt.NullLocator())
        if values and max(values) > 10 * min(values):  # log only across a decade or more
            ax.set_yscale("log")
        ax.set_xlabel("training steps")
        ax.set_title(metric)
    axes[-1].legend(fontsize=7, loc="upper left", bbox_to_anchor=(1.02, 1.0))
    fig.suptitle(title)
    fig.tight_layout()
    files.save_figure(fig, path, dpi=80)
    plt.close(fig)
