"""Claim S1 (appendix "Comparing MIP with Consistency Models"): at the same two network calls,
MIP matches or beats few-step shortcut policies, and trains in about half of CTM's time.

    python -m minipusht shortcuts
    python -m minipusht shortcuts --seeds 0 1 2 --out minipusht/results   # the committed results

Every policy has the P1 defaults (network, data, 10k steps). CTM and LMD distil the P1 flow of
the same seed (its training time counts in theirs: ``train_minutes`` is end to end); MeanFlow
learns its map from the data alone. The shortcut policies and MIP sample with 2 network calls,
flow with 2 and with its default 9 Euler steps. Each row minus MIP, paired by seed on the P1
evaluation states, is in ``shortcuts_paired.csv``. The training minutes of the table are the
ones each checkpoint recorded (its own run, under whatever else shared the machine); the
like-with-like ratio of training costs, measured in one run, is ``python -m minipusht.bench``'s.
"""

from __future__ import annotations

from minipusht import report
from minipusht.policies import zoo
from minipusht.policies.training import train
from minipusht.studies import Study, common

OBJECTIVES = ("mip", "ctm", "lmd", "meanflow", "flow")
# The paper's table, Tool-Hang (state-based; Chi's U-Net, the architecture nearest ours; MIP's
# and flow's row of the same network): success, best / average over the last 5 checkpoints of
# 3 seeds. Our single final checkpoint compares with the average, drawn on the success panel.
PAPER_TOOL_HANG = {"mip": (0.80, 0.64), "ctm": (0.46, 0.37), "lmd": (0.74, 0.52),
                   "flow NFE 9": (0.84, 0.70)}  # fmt: skip
PAPER = {k: f"{best:.2f} / {avg:.2f}" for k, (best, avg) in PAPER_TOOL_HANG.items()}


def needs(seed: int) -> list[zoo.Entry]:
    return [zoo.entry(o, seed) for o in OBJECTIVES]


def evals(e: zoo.Entry) -> list[tuple[dict, dict]]:
    """Flow at 2 and 9 Euler steps; every other policy at its default of 2 network calls."""
    if e.config.objective == "flow":
        return [({"nfe": n}, {"nfe": n}) for n in (2, 9)]
    return [({"nfe": 2}, {})]


def key(e: zoo.Entry) -> dict:
    """The method, and its recorded training minutes: end to end and the teacher's part."""
    meta = train(e.config, e.dataset, e.seed, progress=False)[1]
    return {
        "method": e.config.objective,
        "train_minutes": round(float(meta["train_seconds"]) / 60, 4),
        "teacher_minutes": round(float(meta.get("teacher_seconds", 0.0)) / 60, 4),
    }


def run(*, seeds, jobs, episodes, out_dir, progress):
    out_dir = common.out_dir("shortcuts", out_dir)
    entries = [e for s in seeds for e in needs(s)]
    rows = common.evaluate_entries(entries, jobs, episodes, progress, key, evals)
    for r in rows:
        r["label"] = r["method"] + (f" NFE {r['nfe']}" if r["method"] == "flow" else "")
    report.write_csv(out_dir / "shortcuts_runs.csv", rows)
    summary = report.mean_std(rows, ("label",), ("success", "score", "train_minutes"))
    for s in summary:
        s["paper_tool_hang_success"] = PAPER.get(s["label"], "")
    report.write_csv(out_dir / "shortcuts.csv", summary)
    common.write_paired(rows, "mip", "label", out_dir / "shortcuts_paired.csv")
    figure(summary, rows, out_dir / "shortcuts.png")
    return rows


def figure(summary: list[dict], rows: list[dict], path) -> None:
    """Score (the paper's metric), success and end-to-end training minutes per policy (the
    teacher's part hatched), mean ± std over seeds with one dot per seed; the paper's Tool-Hang
    success averages as hollow markers on the success panel (another task: a reference only)."""
    labels = [s["label"] for s in summary]
    several = len(rows) > len(summary)
    titles = {"score": "score (mean max coverage / 0.95)", "success": "success (coverage > 0.95)",
              "train_minutes": "training minutes, end to end"}  # fmt: skip
    fig, axes = report.figure(1, 3, figsize=(12, 3.6))
    for ax, (value, title) in zip(axes, titles.items(), strict=True):
        report.bars(ax, labels, summary, value, rows if several else None, "label")
        ax.set_title(title, fontsize=9)
    axes[0].set_ylabel("mean ± std over seeds" if several else "one seed")
    for ax in axes[:2]:
        ax.set_ylim(0, 1.05)
    teacher = [
        sum(float(r["teacher_minutes"]) for r in rows if r["label"] == lab)
        / max(1, sum(r["label"] == lab for r in rows))
        for lab in labels
    ]
    axes[2].bar(range(len(labels)), teacher, fill=False, hatch="//", edgecolor="#33577a",
                label="teacher flow's part")  # fmt: skip
    axes[2].legend(fontsize=7)
    marks = [(i, PAPER_TOOL_HANG[lab][1]) for i, lab in enumerate(labels) if lab in PAPER_TOOL_HANG]
    report.paper_marks(axes[1], marks, "paper (Tool-Hang, average of last 5)")
    axes[1].legend(fontsize=7, loc="upper center")
    report.save(fig, path)


STUDY = Study(
    name="shortcuts",
    summary="MIP against CTM, LMD and MeanFlow at 2 network calls",
    claims=("S1",),
    paper=PAPER,
    needs=needs,
    run=run,
)
