"""Closed-loop ablations: C1/C3 variants, C4 loss, P3 nearest neighbours, P4 chunk length,
P5 dataset quality, and a high-precision Push-T for the C1/C2 gap.

    python -m minipusht variants    # C1, C3: TSD, MIP-NoSup, MIP-Dagger, RR, SF, MIP-Obs, ...
    python -m minipusht loss        # C4: L1 vs L2 for regression, flow, MIP
    python -m minipusht knn         # P3: a VINN-style nearest-neighbour policy, chunk 1-32
    python -m minipusht chunk       # P4: chunk length 1, 8, 16, 32 for regression, flow, MIP
    python -m minipusht quality     # P5: deterministic, multimodal, noisy, delayed experts
    python -m minipusht precision   # the variants at success thresholds 0.95 and 0.98

Every policy keeps the P1 defaults except the one thing its study varies (``zoo``); each is
evaluated on the P1 evaluation states. Success rates carry the std over seeds, or with one
seed the binomial standard error over episodes (``report.mean_std``). Chunked policies
execute half their chunk before re-planning (8 of 16, Diffusion Policy's ratio; 1 of 1).
"""

from __future__ import annotations

from dataclasses import dataclass, replace

import numpy as np

from minipusht import probe, report, zoo
from minipusht.policy import TrainConfig
from minipusht.train_eval import DEFAULT_DATA, evaluate

PAPER_C1 = {  # Tool-Hang success (claim C1)
    "tsd": 0.80,
    "mip": 0.80,
    "mip_nosup[printed]": 0.42,
    "mip_dagger": 0.64,
    "residual_regression": 0.54,
    "straight_flow": "0.54 / 0.55 / 0.52 (NFE 1/3/9)",
}
THRESHOLDS = (0.95, 0.98)


def n_action(horizon: int) -> int:
    return max(1, horizon // 2)


def closed_loop(policy, episodes: int, **kwargs) -> dict:
    """Success (with its binomial s.e.) and mean max score over the P1 evaluation states."""
    r = evaluate(
        policy, episodes, seed=0, n_action=n_action(policy.config.horizon), progress=False, **kwargs
    )
    return report.outcome(r, episodes)


def _study(name, seeds, jobs, episodes, out_dir, progress, key, evals=None) -> list[dict]:
    """Evaluate every zoo entry of study ``name`` (``key(entry)`` -> its label columns; ``evals
    (entry)`` -> a list of (extra columns, evaluate kwargs)); write CSVs; return the rows."""
    entries = zoo.needs(name, tuple(seeds))
    zoo.prepare(entries, jobs, progress)
    rows = []
    for e in entries:
        policy = zoo.load(e)
        for extra, kwargs in evals(e) if evals else [({}, {})]:
            rows.append(key(e) | extra | {"seed": e.seed} | closed_loop(policy, episodes, **kwargs))
            print(rows[-1], flush=True)
    report.write_csv(out_dir / f"{name}_runs.csv", rows)
    return rows


def _label(e: zoo.Entry) -> str:
    return e.config.objective + (f"[{e.config.variant}]" if e.config.variant else "")


def _bars(summary, rows, label_key, path, title, paper=None) -> None:
    """Success and score bars per label, one dot per seed when there are several."""
    labels = [str(s[label_key]) for s in summary]
    several = len(rows) > len(summary)
    fig, axes = report.figure(1, 2, figsize=(max(8, 0.9 * len(labels) + 3), 3.6))
    for ax, value in zip(axes, ("success", "score"), strict=True):
        report.bars(ax, labels, summary, value, rows if several else None, label_key)
        ax.set_title(f"{title}: {value}", fontsize=9)
        ax.set_ylim(0, 1.05)
    for i, label in enumerate(labels):
        if paper and isinstance(paper.get(label), float):
            axes[0].plot(i, paper[label], "r_", ms=14, mew=2)
    if paper:
        axes[0].plot([], [], "r_", ms=10, mew=2, label="paper (Tool-Hang)")
        axes[0].legend(fontsize=7)
    report.save(fig, path)


def variants(seeds=(0,), jobs=1, episodes=100, out_dir=report.RESULTS_DIR, progress=True):
    def evals(e):
        if e.config.objective == "straight_flow":
            return [({"nfe": n}, {"nfe": n}) for n in (1, 3, 9)]
        return [({"nfe": ""}, {})]

    rows = _study(
        "variants", seeds, jobs, episodes, out_dir, progress, lambda e: {"method": _label(e)}, evals
    )
    for r in rows:
        r["label"] = r["method"] + (f" NFE {r['nfe']}" if r["nfe"] != "" else "")
    summary = report.mean_std(rows, ("label",), ("success", "score"))
    report.write_csv(out_dir / "variants.csv", summary)
    _bars(summary, rows, "label", out_dir / "variants.png", "objectives and variants", PAPER_C1)
    return rows


def loss(seeds=(0,), jobs=1, episodes=100, out_dir=report.RESULTS_DIR, progress=True):
    rows = _study(
        "loss",
        seeds,
        jobs,
        episodes,
        out_dir,
        progress,
        lambda e: {"label": f"{e.config.objective} {e.config.loss.upper()}"},
    )
    summary = report.mean_std(rows, ("label",), ("success", "score"))
    report.write_csv(out_dir / "loss.csv", summary)
    _bars(summary, rows, "label", out_dir / "loss.png", "L1 vs L2 training loss")
    return rows


def quality(seeds=(0,), jobs=1, episodes=100, out_dir=report.RESULTS_DIR, progress=True):
    styles = {v: k for k, v in zoo.QUALITY_DATA.items()}
    rows = _study(
        "quality",
        seeds,
        jobs,
        episodes,
        out_dir,
        progress,
        lambda e: {"label": f"{e.config.objective} {styles[e.dataset]}"},
    )
    summary = report.mean_std(rows, ("label",), ("success", "score"))
    report.write_csv(out_dir / "quality.csv", summary)
    _bars(summary, rows, "label", out_dir / "quality.png", "expert style (200 demos each)")
    return rows


def _lines(summary, path, title, methods) -> None:
    fig, axes = report.figure(1, 2, figsize=(9, 3.4))
    for ax, value in zip(axes, ("success", "score"), strict=True):
        for m in methods:
            mine = [s for s in summary if s["method"] == m]
            ax.errorbar(
                [s["horizon"] for s in mine],
                [s[f"{value}_mean"] for s in mine],
                [s[f"{value}_std"] for s in mine],
                fmt="-o",
                ms=4,
                capsize=2,
                label=m,
            )
        ax.set(
            xscale="log",
            xticks=zoo.HORIZONS,
            xticklabels=[str(h) for h in zoo.HORIZONS],
            xlabel="chunk length (executes half, at least 1)",
            ylim=(0, 1.05),
        )
        ax.set_title(f"{title}: {value}", fontsize=9)
        ax.grid(alpha=0.3)
    axes[0].legend(fontsize=7)
    report.save(fig, path)


def chunk(seeds=(0,), jobs=1, episodes=100, out_dir=report.RESULTS_DIR, progress=True):
    rows = _study(
        "chunk",
        seeds,
        jobs,
        episodes,
        out_dir,
        progress,
        lambda e: {"method": e.config.objective, "horizon": e.config.horizon},
    )
    summary = report.mean_std(rows, ("method", "horizon"), ("success", "score"))
    report.write_csv(out_dir / "chunk.csv", summary)
    _lines(summary, out_dir / "chunk.png", "chunk length", zoo.CORE)
    return rows


def precision(seeds=(0,), jobs=1, episodes=100, out_dir=report.RESULTS_DIR, progress=True):
    """The variants' policies on Push-T with a stricter success threshold (the episode runs on
    until coverage exceeds it; the standard task is unchanged at 0.95)."""

    def evals(e):
        return [({"threshold": t}, {"env_kwargs": {"success_threshold": t}}) for t in THRESHOLDS]

    rows = _study(
        "precision",
        seeds,
        jobs,
        episodes,
        out_dir,
        progress,
        lambda e: {"method": _label(e)},
        evals,
    )
    summary = report.mean_std(rows, ("method", "threshold"), ("success", "score"))
    report.write_csv(out_dir / "precision.csv", summary)
    methods = list(dict.fromkeys(r["method"] for r in rows))
    fig, ax = report.figure(figsize=(max(8, 0.9 * len(methods) + 3), 3.6))
    width = 0.8 / len(THRESHOLDS)
    for k, t in enumerate(THRESHOLDS):
        mine = [s for s in summary if s["threshold"] == t]
        ax.bar(
            np.arange(len(mine)) + (k - 0.5) * width,
            [s["success_mean"] for s in mine],
            width,
            yerr=[s["success_std"] for s in mine],
            capsize=2,
            label=f"coverage > {t}",
        )
    ax.set_xticks(np.arange(len(methods)), [m.replace("_", "\n") for m in methods], fontsize=7)
    ax.set_title("success at the standard and a high-precision threshold", fontsize=9)
    ax.legend(fontsize=7)
    report.save(fig, out_dir / "precision.png")
    return rows


# ----------------------------------------------------------------------------- P3
@dataclass
class NearestNeighbourPolicy:
    """VINN-style: the softmax(-distance)-weighted mean of the action chunks of the ``k``
    nearest demonstration steps (normalised observation histories, L2)."""

    demos: probe.Demos
    k: int = 5
    config: TrainConfig = TrainConfig(objective="knn")

    def predict(self, history, *, nfe=None, noise=None, generator=None) -> np.ndarray:
        query = self.demos.encode_histories(np.asarray(history))
        index = probe.nearest(self.demos.obs, query, self.k)
        dist = np.linalg.norm(self.demos.obs[index] - query[:, None], axis=-1)
        w = np.exp(-(dist - dist.min(1, keepdims=True)))
        w /= w.sum(1, keepdims=True)
        return np.einsum("bk,bkhd->bhd", w, self.demos.steps["chunks"][index])


def knn(seeds=(0,), jobs=1, episodes=100, out_dir=report.RESULTS_DIR, progress=True):
    """No training: the policy is the shipped demonstrations; ``seeds`` is unused."""
    rows = []
    for horizon in zoo.HORIZONS:
        demos = probe.Demos.of(DEFAULT_DATA, horizon=horizon)
        policy = NearestNeighbourPolicy(demos, config=replace(TrainConfig(), horizon=horizon))
        rows.append(
            {"method": "knn (k=5)", "horizon": horizon, "seed": ""} | closed_loop(policy, episodes)
        )
        print(rows[-1], flush=True)
    report.write_csv(out_dir / "knn_runs.csv", rows)
    summary = report.mean_std(rows, ("method", "horizon"), ("success", "score"))
    report.write_csv(out_dir / "knn.csv", summary)
    _lines(summary, out_dir / "knn.png", "nearest-neighbour policy", ["knn (k=5)"])
    return rows
