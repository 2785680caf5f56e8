"""Claim P1: on state-based Push-T, regression, flow and MIP perform about the same.

    python -m minipusht p1            # trains (or loads) 5 objectives x 3 seeds, evaluates each
    python -m minipusht p1 --jobs 2 --ship --out minipusht/results   # the committed results

Every policy: the default ``TrainConfig`` (the training recipe of ``python -m minipusht recipe``:
history 2, chunk 16, execute 8, see its docstring) on the shipped deterministic demonstrations;
``EPISODES`` evaluation episodes from the same initial states, the test stream
(``data.test_reset_seeds(0, EPISODES)``, never used to choose a setting), for every policy, so
that differences come from the policies, not from the draw of initial states.
Flow is sampled with 9 Euler steps from Gaussian noise (its default), the others with their
defaults. Writes to ``--out`` (``outputs/minipusht/p1`` unless told):
``p1_runs.csv`` (one row per policy), ``p1_summary.csv`` (mean and sample std over seeds),
``p1_paired.csv`` (each objective minus regression, paired by seed, with its 95% t interval),
``p1.png`` (bar chart), ``p1_filmstrip.png`` and ``p1_rollouts.gif`` (the first evaluation
episode of each objective's seed-0 policy). The policies are zoo entries (``entries``): trained
by ``zoo.prepare`` and evaluated by ``common.evaluate_entries`` like every other study's.
``--ship`` copies every checkpoint (float16) into ``minipusht/checkpoints/`` (``zoo.ship``,
within its size limit) so that ``minipusht.load_policy(objective, seed)`` finds it.

The paper's number for Push-T is the mean over episodes of the episode's maximum reward
``clip(coverage / 0.95, 0, 1)`` (its evaluation code calls it success): our ``score``. Our
``success`` (coverage > 0.95 at some step) is the stricter second column.
"""

from __future__ import annotations

import time
from pathlib import Path

from minipusht import report
from minipusht.policies import zoo
from minipusht.policies.render import filmstrip, rollout_gif
from minipusht.policies.training import DEFAULT_DATA, find_checkpoint
from minipusht.report import mean_std, write_csv
from minipusht.studies import Option, Study, common
from toyexp.plumbing.cli import count

OBJECTIVES = zoo.P1_OBJECTIVES
EPISODES = 200  # per policy: the headline table
NFE = {"flow": 9}
FRAME_EVERY = 2  # env steps between the recorded frames of the figures
# Appendix state-based Push-T table of the paper: (best range, average range) of its Push-T
# metric, the mean max reward: our score.
PAPER_RANGES = {
    "flow": ((0.91, 0.98), (0.89, 0.95)),
    "regression": ((0.92, 0.95), (0.83, 0.89)),
    "mip": ((0.94, 0.97), (0.92, 0.95)),
}
PAPER = {k: " / ".join(f"{lo:.2f}-{hi:.2f}" for lo, hi in v) for k, v in PAPER_RANGES.items()}


def entries(
    seeds, objectives=OBJECTIVES, data: str = DEFAULT_DATA, steps: int | None = None
) -> list[zoo.Entry]:
    """The zoo entries of ``objectives`` x ``seeds`` (objective-major), trained on ``data``
    for ``steps`` (the ``TrainConfig`` default when None)."""
    changes = {} if steps is None else {"steps": steps}
    return [zoo.entry(o, s, data, **changes) for o in objectives for s in seeds]


def needs(seed: int) -> list[zoo.Entry]:
    return entries((seed,))


def key(e: zoo.Entry) -> dict:
    return {"objective": e.config.objective}


def evals(e: zoo.Entry) -> list[tuple[dict, dict]]:
    """One evaluation, flow at ``NFE`` Euler steps (its default, recorded in the rows)."""
    nfe = NFE.get(e.config.objective)
    return [({"nfe": "" if nfe is None else nfe}, {"nfe": nfe})]


def _trained(e: zoo.Entry) -> dict:
    """The training columns of ``e``'s row: its recorded training seconds and checkpoint."""
    path = find_checkpoint(e.config, zoo.dataset_sha256(e.dataset), e.seed)
    return {"train_seconds": round(zoo.train_seconds(e), 1), "checkpoint": path.name}


def run(*, seeds, jobs, episodes, out_dir, progress, data, steps, objectives, ship) -> list[dict]:
    """Train (through the zoo) and evaluate every (objective, seed); write the CSVs and
    figures; return the rows.

    ``jobs > 1`` trains and evaluates that many policies at once in worker processes with one
    torch thread each (training times in the CSV are then per process, on a shared CPU).
    ``ship`` copies the checkpoints into the shipped folder (``zoo.ship``, within its size
    limit)."""
    out_dir = common.out_dir("p1", out_dir)
    start = time.perf_counter()
    todo = entries(seeds, objectives, data, steps)
    rows = common.evaluate_entries(todo, jobs, episodes, progress, key, evals)
    rows = [r | _trained(e) for r, e in zip(rows, todo, strict=True)]
    if ship:
        zoo.ship(todo)
    # Rollouts for the figures: the first seed's policy of each objective, first initial state.
    films = {}
    for e in entries(seeds[:1], objectives, data, steps):
        result = common.rollout(zoo.load(e), 1, nfe=NFE.get(e.config.objective), record=1,
                                record_every=FRAME_EVERY)  # fmt: skip
        films[e.config.objective] = result["frames"][0]
    summary = summarise(rows)
    out_dir.mkdir(parents=True, exist_ok=True)
    write_csv(out_dir / "p1_runs.csv", rows)
    write_csv(out_dir / "p1_summary.csv", summary)
    paired = common.write_paired(rows, "regression", "objective", out_dir / "p1_paired.csv")
    plot_bars(summary, rows, out_dir / "p1.png")
    filmstrip(films, out_dir / "p1_filmstrip.png", every=FRAME_EVERY)
    rollout_gif(films, out_dir / "p1_rollouts.gif")
    print(f"wall time {time.perf_counter() - start:.0f} s; results in {out_dir}")
    for row in summary:
        print(
            f"{row['objective']:20s} score {row['score_mean']:.3f} ± {row['score_std']:.3f}"
            f"  success {row['success_mean']:.3f} ± {row['success_std']:.3f}"
        )
    print("paired by seed against regression (mean difference, 95% t interval over seeds):")
    for row in paired:
        print(
            f"  {row['objective']:20s} {row['value']:7s} {row['diff']:+.3f} "
            f"[{row['low']:+.3f}, {row['high']:+.3f}] {row['verdict']}"
        )
    return rows


INTERVALS = ("score_ci_low", "score_ci_high", "success_ci_low", "success_ci_high")


def summarise(rows: list[dict]) -> list[dict]:
    """Mean and sample standard deviation over seeds per objective (``report.mean_std``), their
    95% intervals where the rows record their ``episodes``, the mean training seconds and the
    paper's score range."""
    out = []
    for s in mean_std(rows, ("objective",), ("success", "score", "train_seconds")):
        out.append({
            "objective": s["objective"],
            "n": s["n"],
            **{k: s[k] for k in ("success_mean", "success_std", "score_mean", "score_std")},
            **{k: s[k] for k in INTERVALS if k in s},
            "train_seconds_mean": round(s["train_seconds_mean"], 1),
            "paper_score_best_avg": PAPER.get(s["objective"], ""),
        })  # fmt: skip
    return out


def plot_bars(summary: list[dict], rows: list[dict], path: Path) -> None:
    """Score and success per objective (``report.bars``: mean ± std over seeds, the 95% interval,
    one dot per seed), with the paper's Push-T score ranges beside the score bars."""
    names = [r["objective"] for r in summary]
    fig, axes = report.figure(1, 2, figsize=(10, 3.6), sharey=True)
    for ax, key, title in (
        (axes[0], "score", "score (the paper's metric: mean max reward)"),
        (axes[1], "success", "success (coverage > 0.95)"),
    ):
        report.bars(ax, names, summary, key, rows, "objective", width=0.55)
        if key == "score":  # the paper's ranges, same task and metric: best, last-5 average
            for i, name in enumerate(names):
                for k, (lo, hi) in enumerate(PAPER_RANGES.get(name, ())):
                    xi, colour = i + 0.34 + 0.1 * k, ("tab:red", "darkred")[k]
                    ax.plot([xi, xi], [lo, hi], color=colour, lw=1.5)
                    ax.plot([xi, xi], [lo, hi], "o", mfc="white", mec=colour, ms=4)
            for k, label in enumerate(("best checkpoint", "average of the last 5")):
                ax.plot([], [], "o-", mfc="white", color=("tab:red", "darkred")[k],
                        label=f"paper, Push-T state: {label}")  # fmt: skip
            ax.legend(fontsize=7, loc="lower left")
        ax.set_ylim(0, 1.05)
        ax.set_title(f"Push-T, {title}\nbars: mean over seeds, dots: seeds", fontsize=9)
    report.save(fig, path)


STUDY = Study(
    name="p1",
    summary="regression, flow, MIP, straight flow, residual regression x 3 seeds",
    claims=("P1",),
    paper=PAPER,
    needs=needs,
    run=run,
    description=(
        "Train (or load) and evaluate the five objectives over three seeds; write CSV, bar "
        "chart, filmstrip and GIF to --out (default outputs/minipusht/p1; the committed "
        "results: --out minipusht/results)."
    ),
    seeds=(0, 1, 2),
    jobs=1,
    episodes=EPISODES,
    options=(
        Option("data", DEFAULT_DATA),
        Option("steps", None, "override TrainConfig.steps", type=count(1)),
        Option(
            "objectives",
            OBJECTIVES,
            "a subset of the five (regression first: the paired baseline)",
            choices=OBJECTIVES,
            nargs="+",
        ),  # fmt: skip
        Option(
            "ship", help="copy every checkpoint (float16) to minipusht/checkpoints/", flag=True
        ),  # fmt: skip
    ),
)
