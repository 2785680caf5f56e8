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
episode of each objective's seed-0 policy). ``--ship`` copies every checkpoint (float16) into
``minipusht/checkpoints/`` so that ``minipusht.load_policy(objective, seed)`` finds it.

The paper's number for Push-T is the mean over episodes of the episode's maximum reward
``clip(coverage / 0.95, 0, 1)`` (its evaluation code calls it success): our ``score``. Our
``success`` (coverage > 0.95 at some step) is the stricter second column.
"""

from __future__ import annotations

import time
from pathlib import Path

from minipusht import report
from minipusht.policies import zoo
from minipusht.policies.chunk import TrainConfig
from minipusht.policies.evaluation import evaluate
from minipusht.policies.render import filmstrip, rollout_gif
from minipusht.policies.training import DEFAULT_DATA, SHIPPED_DIR, train
from minipusht.report import mean_std, paired_differences, write_csv
from minipusht.studies import common
from toyexp import files, sweep
from toyexp.cli import count

CLAIMS = ("P1",)
SUMMARY = "regression, flow, MIP, straight flow, residual regression x 3 seeds"
DESCRIPTION = (
    "Train (or load) and evaluate the five objectives over three seeds; write CSV, bar chart, "
    "filmstrip and GIF to --out (default outputs/minipusht/p1; the committed results: --out "
    "minipusht/results)."
)
SEEDS, JOBS, EPISODES = (0, 1, 2), 1, 200  # the command's defaults
OBJECTIVES = zoo.P1_OBJECTIVES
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


def needs(seed: int) -> list[zoo.Entry]:
    return [zoo.entry(o, seed) for o in OBJECTIVES]


def add_arguments(parser) -> None:
    """The options beyond every study's."""
    parser.add_argument("--data", default=DEFAULT_DATA)
    parser.add_argument("--steps", type=count(1), default=None, help="override TrainConfig.steps")
    parser.add_argument(
        "--objectives",
        nargs="+",
        choices=OBJECTIVES,
        default=list(OBJECTIVES),
        help="a subset of the five (regression first: the paired baseline)",
    )
    parser.add_argument(
        "--ship",
        action="store_true",
        help="copy every checkpoint (float16) to minipusht/checkpoints/",
    )


def cli(args) -> None:
    run(
        seeds=tuple(args.seeds),
        episodes=args.episodes,
        dataset=args.data,
        steps=args.steps,
        objectives=tuple(args.objectives),
        ship=args.ship,
        jobs=args.jobs,
        progress=not args.quiet,
        out_dir=args.out,
    )


def _config(objective: str, steps: int | None) -> TrainConfig:
    """The default ``TrainConfig`` of ``objective``, with ``steps`` overridden when given."""
    return TrainConfig(objective=objective, **({} if steps is None else {"steps": steps}))


def _one(task: tuple) -> dict:
    """Train (or load) and evaluate one (objective, seed); a top-level function for workers."""
    objective, seed, episodes, dataset, steps, progress = task
    policy, meta = train(_config(objective, steps), dataset, seed, progress=progress)
    result = evaluate(policy, episodes, seed=0, nfe=NFE.get(objective), progress=progress)
    return {
        "objective": objective,
        "seed": seed,
        "success": result["success"],
        "score": round(result["score"], 4),
        "episodes": episodes,
        "mean_steps": float(result["steps"].mean()),
        "nfe": NFE.get(objective, ""),
        "train_seconds": round(float(meta["train_seconds"]), 1),
        "eval_seconds": round(result["seconds"], 1),
        "checkpoint": meta["path"],
    }


def run(
    seeds=(0, 1, 2),
    episodes: int = EPISODES,
    dataset: str = DEFAULT_DATA,
    steps: int | None = None,
    out_dir: Path | None = None,
    ship: bool = False,
    jobs: int = 1,
    progress: bool = True,
    objectives: tuple[str, ...] = OBJECTIVES,
) -> list[dict]:
    """Train/evaluate every (objective, seed); write the CSVs and figures; return the rows.

    ``jobs > 1`` runs that many (objective, seed) pairs at once in worker processes with one
    torch thread each (training times in the CSV are then per process, on a shared CPU).
    """
    out_dir = common.out_dir("p1", out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    start = time.perf_counter()
    tasks = [
        (objective, seed, episodes, dataset, steps, progress and jobs == 1)
        for objective in objectives
        for seed in seeds
    ]
    rows = []
    for row in sweep.run(_one, tasks, jobs):
        rows.append(row)
        _report(row)
    for row in rows:
        path = Path(row["checkpoint"])
        if ship and path.parent != SHIPPED_DIR:
            files.write_bytes(SHIPPED_DIR / path.name, path.read_bytes())
        row["checkpoint"] = path.name
    # Rollouts for the figures: the seed-0 policy of each objective from the first initial state.
    films = {}
    for objective in objectives:
        policy, _ = train(_config(objective, steps), dataset, seeds[0], progress=False)
        result = evaluate(
            policy,
            1,
            seed=0,
            nfe=NFE.get(objective),
            record=1,
            record_every=FRAME_EVERY,
            progress=False,
        )
        films[objective] = result["frames"][0]
    summary = summarise(rows)
    paired = [
        row
        for value in ("score", "success")
        for row in paired_differences(rows, "regression", value=value)
    ]
    write_csv(out_dir / "p1_runs.csv", rows)
    write_csv(out_dir / "p1_summary.csv", summary)
    write_csv(out_dir / "p1_paired.csv", paired)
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


def _report(row: dict) -> None:
    print(
        f"{row['objective']:20s} seed {row['seed']}: score {row['score']:.3f} "
        f"success {row['success']:.2f} (train {row['train_seconds']:.0f} s, "
        f"eval {row['eval_seconds']:.0f} s)",
        flush=True,
    )


INTERVALS = ("score_ci_low", "score_ci_high", "success_ci_low", "success_ci_high")


def summarise(rows: list[dict]) -> list[dict]:
    """Mean and sample standard deviation over seeds per objective (``report.mean_std``), their
    95% intervals where the rows record their ``episodes``, the mean training seconds and the
    paper's score range."""
    out = []
    for s in mean_std(rows, ("objective",), ("success", "score", "train_seconds")):
        out.append({
            "objective": s["objective"],
            "seeds": s["n"],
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
    by_n = [{**r, "n": r["seeds"]} for r in summary]  # report.bars counts seeds as "n"
    fig, axes = report.figure(1, 2, figsize=(10, 3.6), sharey=True)
    for ax, key, title in (
        (axes[0], "score", "score (the paper's metric: mean max reward)"),
        (axes[1], "success", "success (coverage > 0.95)"),
    ):
        report.bars(ax, names, by_n, key, rows, "objective", width=0.55)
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
