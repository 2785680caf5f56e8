"""What ``python -m toyexp`` prints and writes for one task configuration, one step each:
the summary table (``summary_of``), the printed tables (``say_tables``), the CSVs
(``write_tables``), the runs a figure shows (``picked_predictions``), the figures
(``plot_figures``) and the curve-distance pairs of a task that declares ``compare``
(``pair_rows``); ``report`` runs them in that order.

Predictions arrive as torch tensors (``toyexp.__main__.execute`` turns the workers' numpy arrays
back into tensors once, on receipt), so nothing here converts them.
"""

from __future__ import annotations

import argparse
import math
from collections.abc import Callable
from dataclasses import dataclass
from types import ModuleType

import torch

from . import tasks
from .plumbing import records
from .runner import task_data
from .tables import plot_steps, reference_rows, summarize, table


@dataclass(frozen=True)
class Summary:
    """One task configuration's results: its module, its data and results (``mine``), the
    metric rows, their ordered mean ± std ``summary``, the ``conds`` and ``steps`` present and
    the columns a table ``show``s (the ones that vary)."""

    task: str
    config: str
    module: ModuleType
    data: tasks.Data
    mine: list[dict]
    rows: list[dict]
    summary: list[dict]
    conds: list[str]
    steps: list[int]
    show: tuple[str, ...]

    @property
    def prefix(self) -> str:
        return f"{self.task}-{self.config}"


def _order(summary, labels, conds, losses):
    def key(row):
        is_ref = row["objective"].startswith("ref:")
        return (
            is_ref,
            labels.index(row["objective"]) if row["objective"] in labels else 0,
            conds.index(row["cond"]) if row["cond"] in conds else 0,
            losses.index(row["loss"]) if row["loss"] in losses else 0,
            row["steps"],
        )

    return sorted(summary, key=key)


def summary_of(task: str, config: str, results: list[dict], args: argparse.Namespace) -> Summary:
    """The results of ``task``'s ``config`` among ``results``, summarised over seeds beside the
    task's reference rows, in the order of ``args``' objectives, conditionings and losses."""
    module = tasks.get(task)
    mine = [r for r in results if r["job"].task == task and r["job"].config == config]
    labels = [spec.label for spec in args.objectives] or list(module.OBJECTIVES)
    conds = args.conds or list(module.CONFIGS[config].conds)
    rows = [row for r in mine for row in r["rows"]]
    summary = _order(
        summarize(rows + reference_rows(task, config, args.seeds)), labels, conds, args.losses
    )
    steps = sorted({row["steps"] for row in rows})
    show = tuple(
        k
        for k, values in (("cond", conds), ("loss", args.losses), ("steps", steps))
        if len(values) > 1
    )
    data = task_data(task, config)
    return Summary(task, config, module, data, mine, rows, summary, conds, steps, show)


def say_tables(s: Summary, shortcuts: bool, say: Callable[[str], None]) -> None:
    """The task's heading and metrics table (with ``shortcuts``, the training-time table)."""
    say(f"\n== {s.task} [{s.config}]: {s.module.describe(s.data)}")
    say(table(s.summary, s.module.TABLE_METRICS, s.show))
    if shortcuts:
        say("\ntraining time in s, end to end (CTM, LMD: their teacher flow's included)")
        say(table([r for r in s.summary if "train_s_mean" in r], ("train_s",), s.show))


def write_tables(s: Summary, out) -> None:
    """``<task>-<config>_runs.csv`` (every row) and ``_summary.csv`` in ``out``."""
    out.mkdir(parents=True, exist_ok=True)
    records.write_csv(out / f"{s.prefix}_runs.csv", s.rows, ".6g")
    records.write_csv(out / f"{s.prefix}_summary.csv", s.summary, ".6g")


def picked_predictions(s: Summary, loss: str, seed: int) -> dict[str, dict]:
    """The predictions a figure shows: every read-out of the runs at the first conditioning,
    ``loss``, ``seed`` and the last number of steps, ``{label: {"pred", "std"}}``."""
    cond, last = s.conds[0], s.steps[-1]
    return {
        label: p
        for r in s.mine
        if (r["job"].cond, r["job"].loss, r["job"].seed) == (cond, loss, seed)
        and r["rows"][0]["steps"] == last
        for label, p in r["preds"].items()
    }


def plot_figures(s: Summary, preds: dict[str, dict], loss: str, out) -> None:
    """The task's figure of ``preds`` beside their summary rows (``<prefix>.png``) and, for a
    sweep over steps, the metrics against steps (``<prefix>_steps.png``)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    cond, last = s.conds[0], s.steps[-1]
    plotted = [
        row
        for row in s.summary
        if row["cond"] in (cond, "-") and row["loss"] in (loss, "-") and row["steps"] in (last, 0)
    ]
    fig = s.module.plot(preds, s.data, plotted, out / f"{s.prefix}.png")
    plt.close(fig)
    if len(s.steps) > 1:
        plot_steps(
            s.summary,
            s.module.KEY_METRICS,
            f"{s.task} [{s.config}]: metrics vs training steps",
            out / f"{s.prefix}_steps.png",
        )


def pair_rows(s: Summary) -> list[dict]:
    """The task's ``compare`` rows for every (cond, loss, steps) run, by seed, each labelled
    with its task, config and run; none when the task declares no ``compare``."""
    if s.module.compare is None:
        return []
    out = []
    for combo in {(r["job"].cond, r["job"].loss, r["rows"][0]["steps"]) for r in s.mine}:
        by_seed: dict[int, dict[str, torch.Tensor]] = {}
        for r in s.mine:
            if (r["job"].cond, r["job"].loss, r["rows"][0]["steps"]) == combo:
                for label, p in r["preds"].items():
                    by_seed.setdefault(r["job"].seed, {})[label] = p["pred"]
        for row in s.module.compare(by_seed, s.data):
            out.append({"task": s.task, "config": s.config, "objective": row.pop("pair"),
                        "cond": combo[0], "loss": combo[1], "steps": combo[2], **row})  # fmt: skip
    return out


def report(task: str, config: str, results, args) -> tuple[list[str], list[dict]]:
    """Print and write everything for one task configuration; returns the printed text and the
    summary rows."""
    printed: list[str] = []

    def say(text: str) -> None:
        print(text)
        printed.append(text)

    s = summary_of(task, config, results, args)
    say_tables(s, args.shortcuts, say)
    write_tables(s, args.out)
    loss = args.losses[0]
    plot_figures(s, picked_predictions(s, loss, min(args.seeds)), loss, args.out)
    pairs = pair_rows(s)
    if pairs:
        pairs = summarize(sorted(pairs, key=lambda r: (r["cond"], r["loss"], r["steps"])))
        say("\ncurve distance relative to error vs truth (<< 1: the same curve)")
        say(table(pairs, ("rel_high", "rel_smooth", "rel_all"), s.show))
        records.write_csv(args.out / f"{s.prefix}_pairs.csv", pairs, ".6g")
    return printed, s.summary


def shortcut_rows(task: str, config: str, summary: list[dict]) -> list[dict]:
    """Claim S1 in one line per read-out: L2 error, the task's second key metric, training time
    (end to end) and its ratio to MIP's."""
    module = tasks.get(task)
    key = module.KEY_METRICS[1] if len(module.KEY_METRICS) > 1 else None
    timed = [r for r in summary if "train_s_mean" in r]
    mip = next((r["train_s_mean"] for r in timed if r["objective"] == "mip"), math.nan)
    return [
        {
            "task": task,
            "config": config,
            "objective": r["objective"],
            "seeds": r["n"],
            "l2_mean": r["l2_mean"],
            "l2_std": r["l2_std"],
            "key_metric": key or "",
            "key_mean": r[f"{key}_mean"] if key else math.nan,
            "key_std": r[f"{key}_std"] if key else math.nan,
            "train_s_mean": r["train_s_mean"],
            "train_s_std": r["train_s_std"],
            "teacher_s_mean": r.get("teacher_s_mean", 0.0),
            "time_vs_mip": r["train_s_mean"] / mip,
        }
        for r in timed
    ]
