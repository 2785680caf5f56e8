"""Claim M3 (Section 3.1, evidence A): at symmetric states sampled flow actions form one
cluster, and Q-values do not separate clusters.

    python -m minipusht clusters
    python -m minipusht clusters --out minipusht/results   # the committed results (seed 0)

At the most ambiguous states of each flow policy's training data (``probe.critical_states``):
sampled chunks, their 2-means split beside a Gaussian of the same covariance, and Monte-Carlo
Q values of each sample (``q_values``).
"""

from __future__ import annotations

import numpy as np
import torch

from minipusht import MAX_EPISODE_STEPS, report
from minipusht.policies import probe, zoo
from minipusht.studies import Study, common

PAPER = {}  # qualitative: one cluster of samples; Q does not separate the clusters


def needs(seed: int) -> list[zoo.Entry]:
    return [zoo.entry("flow", seed), zoo.entry("flow", seed, zoo.QUALITY_DATA["multimodal"])]


N_CLUSTER_STATES, N_SAMPLES, N_MC = 4, 256, 2


def two_means(x: np.ndarray, seed: int = 0, iters: int = 50) -> np.ndarray:
    """Labels (0/1) of a 2-means clustering of the rows of ``x`` (numpy generator of ``seed``)."""
    rng = np.random.default_rng(seed)
    centres = x[rng.choice(len(x), 2, replace=False)]
    for _ in range(iters):
        labels = np.argmin(((x[:, None] - centres[None]) ** 2).sum(-1), 1)
        centres = np.stack(
            [x[labels == k].mean(0) if (labels == k).any() else centres[k] for k in range(2)]
        )
    return labels


def separation(x: np.ndarray, seed: int = 0) -> float:
    """Distance between the 2-means centres of ``x (N, D)`` over the mean distance of the rows
    to their own centre: large for two clusters, ~1 for one blob."""
    labels = two_means(x, seed)
    centres = np.stack([x[labels == k].mean(0) for k in range(2)])
    within = np.mean(np.linalg.norm(x - centres[labels], axis=1))
    return float(np.linalg.norm(centres[0] - centres[1]) / within)


def gaussian_separation(x: np.ndarray, seed: int = 0) -> float:
    """``separation`` of as many draws from the Gaussian with ``x``'s mean and covariance:
    what one cluster of that shape scores."""
    rng = np.random.default_rng(seed)
    return separation(rng.multivariate_normal(x.mean(0), np.cov(x.T), len(x)), seed)


def shuffled_q_gap(q: np.ndarray, labels: np.ndarray, seed: int = 0, n: int = 200) -> float:
    """The Q gap between the two clusters (in units of Q's std) that cluster labels unrelated
    to Q give: the mean over ``n`` random permutations of ``labels`` (numpy generator of
    ``seed``). The reference for ``q_gap_in_std``: two clusters of 64 and 192 samples differ in
    mean Q by about 0.1 std by chance alone."""
    rng = np.random.default_rng(seed)
    spread = max(q.std(), 1e-9)
    gaps = []
    for _ in range(n):
        shuffled = rng.permutation(labels)
        gaps.append(abs(q[shuffled == 0].mean() - q[shuffled == 1].mean()) / spread)
    return float(np.mean(gaps))


def q_values(
    policy, history: np.ndarray, chunks: np.ndarray, horizon: int, seed: int = 0
) -> np.ndarray:
    """Appendix "Q Function Estimation": execute each chunk's first ``common.n_action`` actions
    from the state, continue with the policy to ``horizon`` steps (the rest of the episode),
    ``N_MC`` rollouts each; Q = mean final reward (Push-T's reward is coverage / 0.95, clipped
    to 1; reaching the goal ends a rollout with reward 1)."""
    starts = np.repeat(history[-1][None], len(chunks) * N_MC, 0)
    first = np.repeat(chunks, N_MC, 0)
    r = common.rollout(
        policy,
        len(starts),
        seed=seed,
        start_states=starts,
        first_chunks=first,
        max_steps=horizon,
    )
    return r["final_reward"].reshape(len(chunks), N_MC).mean(1)


def run(*, seeds, jobs, out_dir, progress):
    """At the ``N_CLUSTER_STATES`` most ambiguous states of each flow policy's training data:
    ``N_SAMPLES`` sampled chunks, their 2-means split (separation = centre distance over the
    mean within-cluster distance, beside a Gaussian of the same covariance) and the Q gap
    between the two clusters in units of Q's std."""
    out_dir = common.out_dir("clusters", out_dir)
    entries = [e for s in seeds for e in needs(s)]
    zoo.prepare(entries, jobs, progress)
    rows, panels, critical = [], [], {}
    for e in entries:
        policy, demos = zoo.load(e), probe.Demos.of(e.dataset)
        index, ambiguity = probe.critical_states(demos, N_CLUSTER_STATES)
        if e.dataset not in critical:
            described = probe.describe_critical_states(demos, index)
            critical[e.dataset] = [{"dataset": e.dataset} | row for row in described]
        for rank, (i, amb) in enumerate(zip(index, ambiguity, strict=True)):
            history = demos.steps["histories"][i]
            generator = torch.Generator().manual_seed(e.seed)
            chunks = policy.predict(np.repeat(history[None], N_SAMPLES, 0), generator=generator)
            z = demos.encode_chunks(chunks)
            labels = two_means(z, e.seed)
            horizon = MAX_EPISODE_STEPS - int(demos.steps["t"][i])
            q = q_values(policy, history, chunks, horizon, e.seed)
            q_gap = abs(q[labels == 0].mean() - q[labels == 1].mean()) / max(q.std(), 1e-9)
            rows.append(
                {
                    "dataset": e.dataset,
                    "seed": e.seed,
                    "state_rank": rank,
                    "ambiguity": round(float(amb), 3),
                    "separation": round(separation(z, e.seed), 3),
                    "gaussian_separation": round(gaussian_separation(z, e.seed), 3),
                    "smaller_cluster": round(float(min(labels.mean(), 1 - labels.mean())), 3),
                    "q_mean": round(float(q.mean()), 4),
                    "q_std": round(float(q.std()), 4),
                    "q_gap_in_std": round(float(q_gap), 3),
                    "q_gap_shuffled_in_std": round(shuffled_q_gap(q, labels, e.seed), 3),
                }
            )
            print(rows[-1], flush=True)
            panels.append((e, rank, z, q, demos.chunks[i]))
    report.write_csv(out_dir / "clusters_runs.csv", rows)
    report.write_csv(out_dir / "clusters_paired.csv", paired(rows))
    report.write_csv(out_dir / "clusters_critical_states.csv",
                     [row for rows_ in critical.values() for row in rows_])  # fmt: skip
    report.write_csv(
        out_dir / "clusters.csv",
        report.mean_std(
            rows,
            ("dataset",),
            (
                "separation",
                "gaussian_separation",
                "smaller_cluster",
                "q_std",
                "q_gap_in_std",
                "q_gap_shuffled_in_std",
            ),  # fmt: skip
        ),
    )
    plot_clusters([p for p in panels if p[0].seed == seeds[0]], out_dir / "clusters.png")
    return rows


def paired(rows: list[dict]) -> list[dict]:
    """Per dataset, paired by seed (each seed's mean over its states): the samples' 2-means
    separation minus a same-covariance Gaussian's (above 0: two clusters, not one blob), and
    the clusters' Q gap minus the gap of shuffled labels (above 0: Q tells the clusters apart)."""
    out = []
    for dataset in dict.fromkeys(r["dataset"] for r in rows):
        mine = [r for r in rows if r["dataset"] == dataset]
        means = []
        for seed in dict.fromkeys(r["seed"] for r in mine):
            of_seed = [r for r in mine if r["seed"] == seed]
            for measure in ("separation", "gaussian_separation", "q_gap_in_std",
                            "q_gap_shuffled_in_std"):  # fmt: skip
                value = float(np.mean([r[measure] for r in of_seed]))
                means.append({"measure": measure, "seed": seed, "value": value})
        for measure, baseline in (("separation", "gaussian_separation"),
                                  ("q_gap_in_std", "q_gap_shuffled_in_std")):  # fmt: skip
            pair = [m for m in means if m["measure"] in (measure, baseline)]
            diffs = report.paired_differences(pair, baseline, "value", by="measure")
            out += [d | {"dataset": dataset} for d in diffs]
    return out


def plot_clusters(panels, path) -> None:
    """One panel per (policy, state): PCA of the samples (and the expert chunk), coloured by Q."""
    datasets = list(dict.fromkeys(p[0].dataset for p in panels))
    fig, axes = report.figure(
        len(datasets),
        N_CLUSTER_STATES,
        figsize=(3 * N_CLUSTER_STATES, 3 * len(datasets)),
        squeeze=False,
    )
    for e, rank, z, q, expert in panels:
        ax = axes[datasets.index(e.dataset), rank]
        mean = z.mean(0)
        _, _, vt = np.linalg.svd(z - mean, full_matrices=False)
        xy = (z - mean) @ vt[:2].T
        sc = ax.scatter(xy[:, 0], xy[:, 1], c=q, s=6, cmap="viridis")
        fig.colorbar(sc, ax=ax, shrink=0.7)
        ex = (expert - mean) @ vt[:2].T
        ax.plot(ex[0], ex[1], "r*", ms=10)
        ax.set_title(f"{e.dataset.split('_')[0]} data, critical state {rank}", fontsize=8)
        ax.set(xticks=[], yticks=[])
    fig.suptitle(
        "flow samples (PCA of the normalised chunks), colour: Monte-Carlo Q (final reward); "
        "red star: the expert's chunk",
        fontsize=9,
    )
    report.save(fig, path, dpi=100)


STUDY = Study(
    name="clusters",
    summary="flow samples and MC Q at critical states",
    claims=("M3",),
    paper=PAPER,
    needs=needs,
    run=run,
    episodes=None,
)
