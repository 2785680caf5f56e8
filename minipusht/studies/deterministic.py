"""Claim M2 (Section 3.1, evidence C): the flow-over-regression gap persists on a dataset
relabelled by a deterministic (z = 0) flow policy; and its analogue on our experts' data.

    python -m minipusht deterministic
    python -m minipusht deterministic --out minipusht/results   # the committed results (seed 0)

The appendix's relabelling (``relabel``) needs a z = 0 flow that succeeds often enough; the
analogue compares the multimodal expert's data with the deterministic expert's (200
demonstrations each, the same initial states).
"""

from __future__ import annotations

import numpy as np

from minipusht import data, report
from minipusht.env import coverage_of_pose
from minipusht.policies import zoo
from minipusht.policies.evaluation import evaluate
from minipusht.policies.training import CACHE_DIR
from minipusht.studies import common

CLAIMS = ("M2",)
SUMMARY = "z = 0 relabelling; data styles"
# Success of flow vs regression (task not named): original data, then the z = 0 relabelling.
PAPER = {"original": (0.78, 0.58), "deterministic": (0.72, 0.64)}


def needs(seed: int) -> list[zoo.Entry]:
    return [zoo.entry("flow", seed)] + [
        zoo.entry(o, seed, zoo.QUALITY_DATA[d])
        for d in ("multimodal", "deterministic")
        for o in zoo.CORE
    ]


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


def run(seeds=(0,), jobs=1, episodes=100, out_dir=None, progress=True):
    """M2 as printed when the z = 0 flow succeeds often enough; always its analogue here: the
    flow-minus-regression gap on the multimodal expert's data vs the deterministic expert's
    (200 demonstrations each, the same initial states)."""
    out_dir = common.out_dir("deterministic", out_dir)
    entries = [e for s in seeds for e in needs(s)]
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
