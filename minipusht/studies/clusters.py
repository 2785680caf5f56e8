"""Claims M1, M2, M3 (Section 3.1, "multimodality is not the answer") and D1 (diversity).

    python -m minipusht mean_action     # M1: flow at z = 0, z ~ N(0, I), mean over 64 z
    python -m minipusht deterministic   # M2: the appendix's z = 0 relabelling, and its analogue
    python -m minipusht clusters        # M3: 256 flow samples at critical states, PCA + MC Q
    python -m minipusht diversity       # D1: which way rollouts go around the T

Every study takes ``--seeds`` (default 0: the shipped or quickly trained policies).
"""

from __future__ import annotations

import gymnasium as gym
import numpy as np
import torch

from minipusht import ENV_ID, MAX_EPISODE_STEPS, data, probe, report, zoo
from minipusht.env import coverage_of_pose
from minipusht.expert import Expert, run_episode
from minipusht.train_eval import CACHE_DIR, evaluate

NOISE_MODES = ("zero", "gaussian", "mean")
PAPER_M1 = {"zero": 0.97, "gaussian": 0.97, "mean": 0.95}  # Push-T, Table B


# ----------------------------------------------------------------------------- M1
def mean_action(seeds=(0,), jobs=1, episodes=100, out_dir=report.RESULTS_DIR, progress=True):
    """Closed-loop success and score of the flow policy per noise mode (9 Euler steps)."""
    entries = zoo.needs("mean_action", tuple(seeds))
    zoo.prepare(entries, jobs, progress)
    rows = []
    for e in entries:
        policy = zoo.load(e)
        for noise in NOISE_MODES:
            r = evaluate(policy, episodes, seed=0, noise=noise, progress=False)
            rows.append(
                {
                    "noise": noise,
                    "seed": e.seed,
                    **report.outcome(r, episodes),
                }
            )
            print(rows[-1], flush=True)
    summary = report.mean_std(rows, ("noise",), ("success", "score"))
    for s in summary:
        s["paper_success"] = PAPER_M1[s["noise"]]
    report.write_csv(out_dir / "mean_action_runs.csv", rows)
    report.write_csv(out_dir / "mean_action.csv", summary)
    fig, axes = report.figure(1, 2, figsize=(8, 3.2), sharey=True)
    for ax, value in zip(axes, ("success", "score"), strict=True):
        report.bars(ax, list(NOISE_MODES), summary, value, rows, "noise")
        ax.set_title(f"flow, 9 Euler steps: {value}", fontsize=9)
    axes[0].plot(range(3), [PAPER_M1[n] for n in NOISE_MODES], "r_", ms=18, mew=2, label="paper")
    axes[0].legend(fontsize=7)
    axes[0].set_ylim(0, 1.05)
    report.save(fig, out_dir / "mean_action.png")
    return rows


# ----------------------------------------------------------------------------- M2
DET_STREAM, DET_ATTEMPTS, DET_MIN_DEMOS = 3, 200, 50


def relabel(
    policy, attempts: int = DET_ATTEMPTS, seed: int = 0, progress: bool = True
) -> data.Dataset | None:
    """Appendix algorithm "Deterministic Dataset Generation": roll ``policy`` out at z = 0 from
    ``attempts`` fresh initial states (reset seeds of a stream of their own) and keep the
    successes as demonstrations; ``None`` when fewer than ``DET_MIN_DEMOS`` succeed."""
    seeds = [data.stream_seed(DET_STREAM, seed, i) for i in range(attempts)]
    r = evaluate(
        policy, attempts, reset_seeds=seeds, noise="zero", trajectories=True, progress=progress
    )
    keep = np.flatnonzero(r["successes"])
    if len(keep) < DET_MIN_DEMOS:
        return None
    states = [r["states"][i][:-1] for i in keep]
    actions = [r["actions"][i] for i in keep]
    cover = [np.array([coverage_of_pose(*s[2:5]) for s in r["states"][i][1:]]) for i in keep]
    return data.Dataset(
        states=np.concatenate(states),
        actions=np.concatenate(actions),
        intended=np.concatenate(actions),
        coverage=np.concatenate(cover),
        episode_ends=np.cumsum([len(a) for a in actions]),
        reset_seeds=np.array(seeds)[keep],
        meta={"style": "flow_z0_relabel", "seed": seed, "attempts": attempts},
    )


def deterministic(seeds=(0,), jobs=1, episodes=100, out_dir=report.RESULTS_DIR, progress=True):
    """M2 as printed when the z = 0 flow succeeds often enough; always its analogue here: the
    flow-minus-regression gap on the multimodal expert's data vs the deterministic expert's
    (200 demonstrations each, the same initial states)."""
    entries = zoo.needs("deterministic", tuple(seeds))
    zoo.prepare(entries, jobs, progress)
    rows = []
    for e in entries:
        if e.config.objective == "flow" and e.dataset == zoo.DEFAULT_DATA:
            relabelled = relabel(zoo.load(e), seed=e.seed, progress=progress)
            kept = 0 if relabelled is None else relabelled.n_episodes
            print(f"z = 0 relabelling, seed {e.seed}: {kept} of {DET_ATTEMPTS} succeed", flush=True)
            rows.append(
                {
                    "dataset": "relabel attempts",
                    "method": "flow z=0",
                    "seed": e.seed,
                    "success": kept / DET_ATTEMPTS,
                    "score": "",
                }
            )
            if relabelled is not None:
                path = CACHE_DIR / "data" / f"flow_z0_relabel_seed{e.seed}.npz"
                data.save(relabelled, path)
                relabelled_entries = [zoo.entry(o, e.seed, str(path)) for o in zoo.CORE]
                zoo.prepare(relabelled_entries, jobs, progress)
                for r_e in relabelled_entries:
                    r = evaluate(zoo.load(r_e), episodes, seed=0, progress=False)
                    rows.append(
                        {
                            "dataset": "flow z=0 relabel",
                            "method": r_e.config.objective,
                            "seed": e.seed,
                            **report.outcome(r, episodes),
                        }
                    )
            continue
        r = evaluate(zoo.load(e), episodes, seed=0, progress=False)
        rows.append(
            {
                "dataset": e.dataset,
                "method": e.config.objective,
                "seed": e.seed,
                **report.outcome(r, episodes),
            }
        )
        print(rows[-1], flush=True)
    report.write_csv(out_dir / "deterministic_runs.csv", rows)
    policies = [r for r in rows if r["score"] != ""]
    summary = report.mean_std(policies, ("dataset", "method"), ("success", "score"))
    report.write_csv(out_dir / "deterministic.csv", summary)
    fig, axes = report.figure(1, 2, figsize=(9, 3.2))
    for ax, value in zip(axes, ("success", "score"), strict=True):
        labels = [f"{s['method']} {s['dataset'].split('_')[0]}" for s in summary]
        keyed = [r | {"label": f"{r['method']} {r['dataset'].split('_')[0]}"} for r in policies]
        report.bars(ax, labels, summary, value, keyed, "label")
        ax.set_title(f"{value}: multimodal vs deterministic expert data (200 demos)", fontsize=8)
    report.save(fig, out_dir / "deterministic.png")
    return rows


# ----------------------------------------------------------------------------- M3
N_CLUSTER_STATES, N_SAMPLES, N_MC = 4, 256, 2


class FirstChunk:
    """``policy`` with its first call per batch replaced by given chunks (``(E, H, 2)``):
    rollouts that start with a chosen action chunk and continue with the policy."""

    def __init__(self, policy, chunks: np.ndarray):
        self.policy, self.config, self.chunks = policy, policy.config, chunks

    def predict(self, history, **kwargs):
        if self.chunks is not None:
            chunks, self.chunks = self.chunks, None
            return chunks
        return self.policy.predict(history, **kwargs)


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


def q_values(
    policy, history: np.ndarray, chunks: np.ndarray, horizon: int, seed: int = 0
) -> np.ndarray:
    """Appendix "Q Function Estimation": execute each chunk's first ``n_action = 8`` actions
    from the state, continue with the policy to ``horizon`` steps (the rest of the episode),
    ``N_MC`` rollouts each; Q = mean final reward (Push-T's reward is coverage / 0.95, clipped
    to 1; reaching the goal ends a rollout with reward 1)."""
    starts = np.repeat(history[-1][None], len(chunks) * N_MC, 0)
    first = np.repeat(chunks, N_MC, 0)
    r = evaluate(
        FirstChunk(policy, first),
        len(starts),
        seed=seed,
        start_states=starts,
        max_steps=horizon,
        progress=False,
    )
    return r["final_reward"].reshape(len(chunks), N_MC).mean(1)


def clusters(seeds=(0,), jobs=1, episodes=100, out_dir=report.RESULTS_DIR, progress=True):
    """At the ``N_CLUSTER_STATES`` most ambiguous states of each flow policy's training data:
    ``N_SAMPLES`` sampled chunks, their 2-means split (separation = centre distance over the
    mean within-cluster distance, beside a Gaussian of the same covariance) and the Q gap
    between the two clusters in units of Q's std."""
    entries = zoo.needs("clusters", tuple(seeds))
    zoo.prepare(entries, jobs, progress)
    rows, panels = [], []
    for e in entries:
        policy, demos = zoo.load(e), probe.Demos.of(e.dataset)
        index, ambiguity = probe.critical_states(demos, N_CLUSTER_STATES)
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
                }
            )
            print(rows[-1], flush=True)
            panels.append((e, rank, z, q, demos.chunks[i]))
    report.write_csv(out_dir / "clusters_runs.csv", rows)
    report.write_csv(
        out_dir / "clusters.csv",
        report.mean_std(
            rows,
            ("dataset",),
            ("separation", "gaussian_separation", "smaller_cluster", "q_std", "q_gap_in_std"),
        ),
    )
    plot_clusters([p for p in panels if p[0].seed == seeds[0]], out_dir / "clusters.png")
    return rows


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


# ----------------------------------------------------------------------------- D1
WINDING_STEPS, WINDING_THRESHOLD = 150, np.pi / 2
ROUTES = ("clockwise", "none", "counter-clockwise")


def winding(states: np.ndarray, steps: int = WINDING_STEPS) -> float:
    """Net angle (radians) the agent turns around the block, in the block's frame, over the
    first ``steps`` steps of a state trajectory ``(T, 5)``: the route taken around the T."""
    s = states[: steps + 1]
    rel = np.unwrap(np.arctan2(s[:, 1] - s[:, 3], s[:, 0] - s[:, 2]) - s[:, 4])
    return float(rel[-1] - rel[0])


def route(angle: float) -> str:
    if angle < -WINDING_THRESHOLD:
        return ROUTES[0]
    return ROUTES[2] if angle > WINDING_THRESHOLD else ROUTES[1]


def expert_trajectories(style: str, reset_seeds: list[int]) -> list[np.ndarray]:
    env = gym.make(ENV_ID)
    expert = Expert(style, seed=0)
    out = []
    for i, reset_seed in enumerate(reset_seeds):
        expert.reset(seed=data.stream_seed(data.EXPERT_STREAM, 0, i))
        out.append(run_episode(env, expert, seed=reset_seed)["obs"])
    env.close()
    return out


def diversity(seeds=(0,), jobs=1, episodes=100, out_dir=report.RESULTS_DIR, progress=True):
    """Route histograms over the same ``episodes`` initial states: the multimodal expert, and
    regression, MIP, flow at z = 0 and flow with z ~ N(0, I) trained on its 200 demos."""
    entries = zoo.needs("diversity", tuple(seeds))
    zoo.prepare(entries, jobs, progress)
    reset_seeds = data.eval_reset_seeds(0, episodes)
    runs = {("expert", "-"): expert_trajectories("multimodal", reset_seeds)}
    for e in entries:
        modes = ("zero", "gaussian") if e.config.objective == "flow" else (None,)
        for noise in modes:
            name = e.config.objective + (f" z={'0' if noise == 'zero' else 'N'}" if noise else "")
            r = evaluate(
                zoo.load(e), episodes, seed=0, noise=noise, trajectories=True, progress=False
            )
            runs[(name, e.seed)] = r["states"]
    rows = []
    for (name, seed), trajectories in runs.items():
        routes = [route(winding(s)) for s in trajectories]
        counts = np.array([routes.count(r) for r in ROUTES]) / len(routes)
        p = counts[counts > 0]
        rows.append(
            {"method": name, "seed": seed}
            | {r: round(float(c), 3) for r, c in zip(ROUTES, counts, strict=True)}
            | {
                f"{r}_se": report.success_se(c, len(routes))
                for r, c in zip(ROUTES, counts, strict=True)
            }
            | {"route_entropy_bits": round(float(-(p * np.log2(p)).sum()), 3)}
        )
        print(rows[-1], flush=True)
    report.write_csv(out_dir / "diversity_runs.csv", rows)
    summary = report.mean_std(rows, ("method",), (*ROUTES, "route_entropy_bits"))
    report.write_csv(out_dir / "diversity.csv", summary)
    fig, ax = report.figure(figsize=(9, 3.4))
    width = 0.8 / len(ROUTES)
    x = np.arange(len(summary))
    for k, r in enumerate(ROUTES):
        ax.bar(
            x + (k - 1) * width,
            [s[f"{r}_mean"] for s in summary],
            width,
            yerr=[s[f"{r}_std"] for s in summary],
            capsize=2,
            label=r,
        )
    ax.set_xticks(x, [s["method"] for s in summary], fontsize=8)
    ax.set_ylabel("fraction of rollouts")
    ax.set_title(
        f"route around the T (net winding over the first {WINDING_STEPS} steps, "
        f"threshold {WINDING_THRESHOLD:.2f} rad), {episodes} shared initial states",
        fontsize=9,
    )
    ax.legend(fontsize=7)
    report.save(fig, out_dir / "diversity.png")
    return rows
