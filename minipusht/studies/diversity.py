"""Claim D1 (appendix "Diversity of GCPs and RCPs"): deterministic policies show about the same
diversity of behaviour as flow sampled stochastically.

    python -m minipusht diversity
    python -m minipusht diversity --seeds 0 1 --out minipusht/results   # the committed results

Behaviour here is the route a rollout takes around the T (``winding``, ``route``), counted over
the same initial states for the multimodal expert and the policies trained on its 200 demos.
``diversity_paired.csv``: each policy's route entropy (and route shares) minus sampled flow's,
paired by seed.
"""

from __future__ import annotations

import gymnasium as gym
import numpy as np

from minipusht import ENV_ID, data, report
from minipusht.expert import Expert, run_episode
from minipusht.policies import zoo
from minipusht.studies import Study, common

PAPER = {}  # qualitative (Kitchen task-completion orders): deterministic ~ stochastic


def needs(seed: int) -> list[zoo.Entry]:
    return [zoo.entry(o, seed, zoo.QUALITY_DATA["multimodal"]) for o in zoo.CORE]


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


def run(*, seeds, jobs, episodes, out_dir, progress):
    """Route histograms over the same ``episodes`` initial states: the multimodal expert, and
    regression, MIP, flow at z = 0 and flow with z ~ N(0, I) trained on its 200 demos."""
    out_dir = common.out_dir("diversity", out_dir)
    entries = [e for s in seeds for e in needs(s)]
    zoo.prepare(entries, jobs, progress)
    reset_seeds = data.test_reset_seeds(0, episodes)  # evaluate's default states
    runs = {("expert", "-"): expert_trajectories("multimodal", reset_seeds)}
    for e in entries:
        modes = ("zero", "gaussian") if e.config.objective == "flow" else (None,)
        for noise in modes:
            name = e.config.objective + (f" z={'0' if noise == 'zero' else 'N'}" if noise else "")
            r = common.rollout(zoo.load(e), episodes, noise=noise, trajectories=True)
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
    policies = [r for r in rows if r["method"] != "expert"]
    paired = []
    for value in ("route_entropy_bits", *ROUTES):
        paired += report.paired_differences(policies, "flow z=N", value, by="method")
    report.write_csv(out_dir / "diversity_paired.csv", paired)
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


STUDY = Study(
    name="diversity",
    summary="which way rollouts go around the T",
    claims=("D1",),
    paper=PAPER,
    needs=needs,
    run=run,
)
