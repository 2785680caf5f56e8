"""Claims C2, A2 and P2: function evaluations, validation loss, and where flow's chunks go.

    python -m minipusht nfe                  # shipped seed-0 policies
    python -m minipusht nfe --seeds 0 1 2 --out minipusht/results   # the committed results

C2 (Section 4.2): only MIP and flow improve with more function evaluations; straight flow
(= MIP without t conditioning, sampled like flow) gains nothing. A2 (appendix "Validation
Loss Is Not a Good Proxy"): flow at NFE 1 / 3 / 9 has the same validation loss but rising
success. P2 (Section 5.1): with more integration steps flow's trajectories go around the T
instead of into it.

Per (method, NFE, seed): closed-loop success and mean max score over the P1 evaluation
states, validation MSE on held-out expert demonstrations (``probe.validation_mse``), and the
fraction of planned waypoints (all 16 of every chunk, on the validation states) that lie
inside the T, beside the expert's own fraction on the same states. ``nfe_chunks.png`` draws
16 sampled flow chunks at NFE 1, 3, 9 and 20 from three validation states (20 is beyond the
paper's list: where more Euler steps stop helping our flow).
"""

from __future__ import annotations

import numpy as np
import torch

from minipusht import report
from minipusht.env import draw_scene
from minipusht.policies import probe, zoo
from minipusht.studies import Study, common

NFES = {
    "regression": (1,),
    "straight_flow": (1, 3, 9),
    "residual_regression": (1, 2),
    "mip": (1, 2),
    "flow": (1, 3, 9, 20),  # 20: beyond the paper's list, where our flow stops improving
}
PAPER = {  # Tool-Hang, Chi-UNet (claim C2): success at each NFE, averaged over 5 checkpoints
    "regression": {1: 0.46},
    "straight_flow": {1: 0.54, 3: 0.55, 9: 0.52},
    "residual_regression": {1: 0.31, 2: 0.33},
    "mip": {1: 0.50, 2: 0.74},
    "flow": {1: 0.32, 3: 0.55, 9: 0.66},
}
PAPER_LABEL = "paper, Tool-Hang success (avg of 5 checkpoints)"


def needs(seed: int) -> list[zoo.Entry]:
    """The policies sampled at several NFE (``run`` adds the regression baseline)."""
    return [zoo.entry(o, seed) for o in ("flow", "straight_flow", "mip", "residual_regression")]


def waypoints_inside_t(policy, demos: probe.Demos, nfe=None, seed: int = 0) -> float:
    """Fraction of predicted chunk waypoints inside the T at the validation states."""
    generator = torch.Generator().manual_seed(seed)
    chunks = policy.predict(demos.steps["histories"], nfe=nfe, generator=generator)
    return float(probe.inside_t(demos.steps["histories"][:, -1], chunks).mean())


def run(*, seeds, jobs, episodes, out_dir, progress) -> list[dict]:
    out_dir = common.out_dir("nfe", out_dir)
    entries = [e for s in seeds for e in needs(s) + [zoo.entry("regression", s)]]
    zoo.prepare(entries, jobs, progress)
    val = probe.validation_demos(probe.Demos.of(entries[0].dataset))
    expert_inside = float(probe.inside_t(val.steps["histories"][:, -1], val.steps["chunks"]).mean())
    rows = []
    for e in entries:
        policy = zoo.load(e)
        for nfe in NFES[e.config.objective]:
            result = common.rollout(policy, episodes, nfe=nfe)
            rows.append(
                {
                    "method": e.config.objective,
                    "nfe": nfe,
                    "seed": e.seed,
                    **report.outcome(result, episodes),
                    "validation_mse": round(probe.validation_mse(policy, val, nfe=nfe), 4),
                    "waypoints_in_t": round(waypoints_inside_t(policy, val, nfe), 4),
                    "expert_waypoints_in_t": round(expert_inside, 4),
                }
            )
            print(rows[-1], flush=True)
    summary = report.mean_std(
        rows, ("method", "nfe"), ("success", "score", "validation_mse", "waypoints_in_t")
    )
    for s in summary:
        s["paper_tool_hang_success"] = PAPER[s["method"]].get(s["nfe"], "")
    report.write_csv(out_dir / "nfe_runs.csv", rows)
    report.write_csv(out_dir / "nfe.csv", summary)
    report.write_csv(out_dir / "nfe_paired.csv", paired(rows))
    plot(summary, expert_inside, out_dir / "nfe.png")
    flow = zoo.load(zoo.entry("flow", seeds[0]))
    plot_chunks(flow, val, out_dir / "nfe_chunks.png")
    return rows


def paired(rows: list[dict]) -> list[dict]:
    """Paired by seed, per method: each NFE minus NFE 1 (C2: does iterating help?) and minus
    the NFE before it (where does it stop helping?), for the score, success, validation MSE
    (lower is better) and the waypoints inside the T."""
    out = []
    for method in dict.fromkeys(r["method"] for r in rows):
        mine = [r | {"nfe": str(r["nfe"])} for r in rows if r["method"] == method]
        nfes = list(dict.fromkeys(r["nfe"] for r in mine))
        for value in ("score", "success", "validation_mse", "waypoints_in_t"):
            lower = value == "validation_mse"
            diffs = report.paired_differences(mine, "1", value, by="nfe", lower_is_better=lower)
            out += [d | {"method": method, "comparison": "minus NFE 1"} for d in diffs]
            for before, after in zip(nfes[1:], nfes[2:], strict=False):
                pair = [r for r in mine if r["nfe"] in (before, after)]
                diffs = report.paired_differences(
                    pair, before, value, by="nfe", lower_is_better=lower
                )
                out += [d | {"method": method, "comparison": "minus the NFE before"} for d in diffs]
    return out


def plot(summary: list[dict], expert_inside: float, path) -> None:
    """Score (the paper's metric), success (with the paper's Tool-Hang success as hollow
    markers in each method's colour), validation MSE and waypoints inside the T against NFE."""
    fig, axes = report.figure(1, 4, figsize=(14, 3.3))
    panels = (
        ("score", "mean max score"),
        ("success", "closed-loop success"),
        ("validation_mse", "validation MSE (normalised)"),
        ("waypoints_in_t", "planned waypoints inside the T"),
    )
    for ax, (value, title) in zip(axes, panels, strict=True):
        colors = report.errorbar_lines(ax, summary, "nfe", value, "method", NFES)
        nfes = sorted({n for counts in NFES.values() for n in counts})
        ax.set(xscale="log", xticks=nfes, xticklabels=[str(n) for n in nfes], xlabel="NFE")
        ax.set_title(title, fontsize=9)
        ax.grid(alpha=0.3)
    for method, color in colors.items():
        report.paper_marks(axes[1], sorted(PAPER[method].items()), None, color)
    axes[1].plot([], [], "o", mfc="white", mec="grey", ms=7, label=PAPER_LABEL)
    axes[1].legend(fontsize=6, loc="lower right")
    axes[3].axhline(expert_inside, color="k", ls=":", label="expert")
    axes[0].legend(fontsize=7)
    axes[3].legend(fontsize=6)
    report.save(fig, path)


def plot_chunks(policy, val: probe.Demos, path, n_samples: int = 16, seed: int = 0) -> None:
    """Rows: three validation states (a third, half and two thirds into the first episode);
    columns: flow's NFEs; lines: ``n_samples`` sampled chunks (agent targets)."""
    first = np.flatnonzero(val.steps["episode"] == 0)
    picks = first[[len(first) // 3, len(first) // 2, 2 * len(first) // 3]]
    nfes = NFES["flow"]
    fig, axes = report.figure(len(picks), len(nfes), figsize=(2.5 * len(nfes), 7.5))
    for row, i in enumerate(picks):
        history = val.steps["histories"][i]
        state = history[-1]
        for col, nfe in enumerate(nfes):
            generator = torch.Generator().manual_seed(seed)
            chunks = policy.predict(
                np.repeat(history[None], n_samples, 0), nfe=nfe, generator=generator
            )
            ax = axes[row, col]
            ax.imshow(draw_scene(512, state[2:5], state[:2]), extent=(0, 512, 512, 0))
            for chunk in chunks:
                ax.plot(chunk[:, 0], chunk[:, 1], "-", color="#d62728", lw=0.8, alpha=0.7)
            expert = val.steps["chunks"][i]
            ax.plot(expert[:, 0], expert[:, 1], "-", color="k", lw=1.5)
            cx, cy = np.clip(state[:2], 100, 412)  # a 200 px window around the agent
            ax.set(xticks=[], yticks=[], xlim=(cx - 100, cx + 100), ylim=(cy + 100, cy - 100))
            if row == 0:
                ax.set_title(f"flow, NFE {nfe}", fontsize=9)
    fig.suptitle(f"{n_samples} sampled chunks (red) and the expert's (black)", fontsize=9)
    report.save(fig, path, dpi=90)


STUDY = Study(
    name="nfe",
    summary="function evaluations",
    claims=("C2", "A2", "P2"),
    paper=PAPER,
    needs=needs,
    run=run,
)
