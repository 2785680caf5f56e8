"""What several studies share: where results go, closed-loop rows over zoo entries, and the
two plots of success and score (bars per label, lines over the chunk length).

Every policy is evaluated on the P1 evaluation states (``rollout(policy, episodes)``);
success rates carry the std over seeds, or with one seed the binomial standard error over
episodes (``report.mean_std``). Chunked policies execute half their chunk before re-planning
(8 of 16, Diffusion Policy's ratio; 1 of 1).
"""

from __future__ import annotations

from pathlib import Path

from minipusht import report
from minipusht.policies import Policy, training, zoo
from toyexp.plumbing import cluster


def out_dir(name: str, out: str | Path | None = None) -> Path:
    """Where study ``name`` writes: ``out`` when given, else ``outputs/minipusht/<name>/``
    (the committed ``minipusht/results`` only when named explicitly)."""
    return Path(out) if out is not None else report.OUTPUTS_DIR / name


def n_action(policy: Policy) -> int:
    """The actions ``policy`` executes per chunk before re-planning: half its chunk (its
    config's ``horizon``), at least one. The one place every study's rollouts take it from."""
    return max(1, policy.horizon // 2)


def rollout(policy: Policy, episodes: int, **kwargs) -> dict:
    """``evaluation.evaluate`` (looked up per call, so that tests can patch it) re-planning
    every ``n_action(policy)`` steps; on the test states (``seed=0``: ``data.test_reset_seeds``)
    without a progress bar unless ``kwargs`` say otherwise."""
    from minipusht.policies import evaluation

    kwargs = {"seed": 0, "progress": False} | kwargs
    return evaluation.evaluate(policy, episodes, n_action=n_action(policy), **kwargs)


def closed_loop(policy: Policy, episodes: int, **kwargs) -> dict:
    """Success (with its binomial s.e.) and mean max score over the test states."""
    return report.outcome(rollout(policy, episodes, **kwargs), episodes)


def _evaluate_entry(task) -> list[dict]:
    """The rows of one entry (worker of ``evaluate_entries``), from the checkpoint's bytes
    that came with the task: a worker on another machine has no cache of the caller's."""
    e, (name, blob), episodes, key, evals = task
    policy = training.load_checkpoint(name, blob)[0]
    rows = []
    for extra, kwargs in evals(e) if evals else [({}, {})]:
        rows.append(key(e) | extra | {"seed": e.seed} | closed_loop(policy, episodes, **kwargs))
        print(rows[-1], flush=True)
    return rows


def evaluate_entries(entries, jobs, episodes, progress, key, evals=None) -> list[dict]:
    """Train what is missing of ``entries`` (``zoo.prepare``), then one closed-loop row per
    entry and evaluation: ``key(entry)`` -> its label columns; ``evals(entry)`` -> a list of
    (extra columns, ``evaluate`` kwargs), default one plain evaluation. ``jobs > 1`` evaluates
    that many entries at once in worker processes (one torch thread each; ``key`` and ``evals``
    must then be module-level functions); the rows keep the order of ``entries``."""
    zoo.prepare(entries, jobs, progress)
    tasks = [(e, _checkpoint_bytes(e), episodes, key, evals) for e in entries]
    done = dict(cluster.each(_evaluate_entry, tasks, jobs, label=lambda t: t[0].label,
                             desc="evaluate", progress=progress))  # fmt: skip
    failures = [out for out in done.values() if isinstance(out, cluster.Failure)]
    cluster.raise_failures(failures, len(tasks), "evaluations")
    return [row for i in range(len(tasks)) for row in done[i]]


def _checkpoint_bytes(e: zoo.Entry) -> tuple[str, bytes]:
    """The file name and bytes of ``e``'s (shipped or cached) checkpoint, trained by
    ``zoo.prepare``."""
    path = training.find_checkpoint(e.config, zoo.dataset_sha256(e.dataset), e.seed)
    if path is None:
        raise FileNotFoundError(f"{e.label} is not trained; run python -m minipusht zoo first")
    return path.name, path.read_bytes()


def write_tables(name: str, rows: list[dict], out_dir: Path, by: tuple[str, ...]) -> list[dict]:
    """``<name>_runs.csv`` (the rows) and ``<name>.csv`` (score and success, mean ± std per
    group of ``by``, and their 95% intervals: ``report.with_intervals``) in ``out_dir``;
    returns the summary."""
    report.write_csv(out_dir / f"{name}_runs.csv", rows)
    summary = report.mean_std(rows, by, ("score", "success"))
    report.write_csv(out_dir / f"{name}.csv", summary)
    return summary


def paired_rows(
    rows: list[dict], baseline: str, by: str, values=("score", "success"), **extra
) -> list[dict]:
    """``report.paired_differences`` of every group of ``by`` against ``baseline``, paired by
    seed, for each of ``values`` (score first: the paper's metric), each row tagged with the
    columns ``extra``."""
    return [d | extra for value in values
            for d in report.paired_differences(rows, baseline, value, by=by)]  # fmt: skip


def write_paired(
    rows: list[dict], baseline: str, by: str, path: Path, values=("score", "success"), **extra
) -> list[dict]:
    """``paired_rows``, written to ``path`` and returned."""
    out = paired_rows(rows, baseline, by, values, **extra)
    report.write_csv(path, out)
    return out


def method_label(e: zoo.Entry) -> str:
    """``objective`` or ``objective[variant]``."""
    return e.config.objective + (f"[{e.config.variant}]" if e.config.variant else "")


def method_key(e: zoo.Entry) -> dict:
    """The label columns ``{"method": method_label(e)}``."""
    return {"method": method_label(e)}


def outcome_bars(
    summary, rows, label_key, path, title, paper=None, paper_label="paper (Tool-Hang success)"
) -> None:
    """Score and success bars per label (the paper's metric, score, first), one dot per seed
    when there are several; ``paper`` (label -> the paper's success rate, on the task
    ``paper_label`` names) drawn as hollow red circles on the success panel where it is a
    number."""
    labels = [str(s[label_key]) for s in summary]
    several = len(rows) > len(summary)
    fig, axes = report.figure(1, 2, figsize=(max(8, 0.9 * len(labels) + 3), 3.6))
    for ax, value in zip(axes, ("score", "success"), strict=True):
        report.bars(ax, labels, summary, value, rows if several else None, label_key)
        ax.set_title(f"{title}: {value}", fontsize=9)
        ax.set_ylim(0, 1.05)
    marks = [(i, paper[lab]) for i, lab in enumerate(labels)
             if paper and isinstance(paper.get(lab), float)]  # fmt: skip
    if marks:
        report.paper_marks(axes[1], marks, paper_label)
        axes[1].legend(fontsize=7)
    report.save(fig, path)


def horizon_lines(summary, path, title, methods, paper=None, paper_label="") -> None:
    """Score (the paper's metric) and success against the chunk length (``zoo.HORIZONS``), one
    mean ± std line per method over a shaded 95% interval (with several seeds); ``paper``
    (horizon -> the paper's success rate, on the task ``paper_label`` names) drawn as hollow
    red circles on the success panel."""
    fig, axes = report.figure(1, 2, figsize=(9, 3.4))
    for ax, value in zip(axes, ("score", "success"), strict=True):
        report.errorbar_lines(ax, summary, "horizon", value, "method", methods)
        ax.set(
            xscale="log",
            xticks=zoo.HORIZONS,
            xticklabels=[str(h) for h in zoo.HORIZONS],
            xlabel="chunk length (executes half, at least 1)",
            ylim=(0, 1.05),
        )
        ax.set_title(f"{title}: {value}", fontsize=9)
        ax.grid(alpha=0.3)
    if paper:
        report.paper_marks(axes[1], sorted(paper.items()), paper_label)
    axes[0].legend(fontsize=7)
    if paper:
        axes[1].legend(fontsize=7)
    report.save(fig, path)
