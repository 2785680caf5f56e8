"""Claim M1 (Section 3.1, "multimodality is not the answer", evidence B): flow evaluated with
z = 0, with z ~ N(0, I) and with the mean over 64 z performs about the same.

    python -m minipusht mean_action
    python -m minipusht mean_action --seeds 0 1 2 --out minipusht/results   # the committed results

The P1 flow policy (9 Euler steps) per noise mode, on the P1 evaluation states; each
deterministic read-out minus z ~ N(0, I), paired by seed, in ``mean_action_paired.csv``.
"""

from __future__ import annotations

from minipusht import report
from minipusht.policies import zoo
from minipusht.studies import Study, common

NOISE_MODES = ("zero", "gaussian", "mean")
# Push-T, Table B. The paper calls these success rates; on Push-T its evaluation code reports the
# mean max reward, our score, so they are drawn and tabled beside our score.
PAPER = {"zero": 0.97, "gaussian": 0.97, "mean": 0.95}


def needs(seed: int) -> list[zoo.Entry]:
    return [zoo.entry("flow", seed)]


def run(*, seeds, jobs, episodes, out_dir, progress):
    """Closed-loop success and score of the flow policy per noise mode (9 Euler steps)."""
    out_dir = common.out_dir("mean_action", out_dir)
    entries = [e for s in seeds for e in needs(s)]
    zoo.prepare(entries, jobs, progress)
    rows = []
    for e in entries:
        policy = zoo.load(e)
        for noise in NOISE_MODES:
            r = common.rollout(policy, episodes, noise=noise)
            rows.append(
                {
                    "noise": noise,
                    "seed": e.seed,
                    **report.outcome(r, episodes),
                }
            )
            print(rows[-1], flush=True)
    summary = report.mean_std(rows, ("noise",), ("score", "success"))
    for s in summary:
        s["paper_score"] = PAPER[s["noise"]]
    report.write_csv(out_dir / "mean_action_runs.csv", rows)
    report.write_csv(out_dir / "mean_action.csv", summary)
    common.write_paired(rows, "gaussian", "noise", out_dir / "mean_action_paired.csv")
    fig, axes = report.figure(1, 2, figsize=(8, 3.2), sharey=True)
    for ax, value in zip(axes, ("score", "success"), strict=True):
        report.bars(ax, list(NOISE_MODES), summary, value, rows, "noise")
        ax.set_title(f"flow, 9 Euler steps: {value}", fontsize=9)
    report.paper_marks(  # the paper's Push-T numbers are scores
        axes[0], [(i, PAPER[n]) for i, n in enumerate(NOISE_MODES)], "paper (Push-T)"
    )
    axes[0].legend(fontsize=7, loc="lower right")
    axes[0].set_ylim(0, 1.05)
    report.save(fig, out_dir / "mean_action.png")
    return rows


STUDY = Study(
    name="mean_action",
    summary="flow at z = 0, z ~ N, mean over 64 z",
    claims=("M1",),
    paper=PAPER,
    needs=needs,
    run=run,
)
