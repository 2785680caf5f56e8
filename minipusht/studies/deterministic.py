"""Claim M2 (Section 3.1, evidence C): the flow-over-regression gap persists on a dataset
relabelled by a deterministic (z = 0) flow policy.

    python -m minipusht deterministic
    python -m minipusht deterministic --seeds 0 1 2 --out minipusht/results   # committed results

The appendix's "Deterministic Dataset Generation" (``relabel``): each seed's P1 flow, read out
at z = 0, rolls out from fresh initial states (a reset-seed stream of its own) until
``DET_DEMOS`` = 200 episodes succeed (at most ``DET_ATTEMPTS``); those episodes, the flow's own
states and actions, are the relabelled dataset (cached in ``.cache/minipusht/data/``). Regression,
flow and MIP are trained on it (P1 defaults, the seed of the flow that relabelled it) and
compared with the same objectives on 200 demonstrations of the deterministic expert (the
original data) and of the multimodal one (an analogue: a dataset with a choice of route).
``deterministic_paired.csv``: flow and MIP minus regression on each dataset, paired by seed.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from minipusht import data, report
from minipusht.env import coverage_of_pose
from minipusht.policies import zoo
from minipusht.policies.training import CACHE_DIR
from minipusht.studies import Study, common


def needs(seed: int) -> list[zoo.Entry]:
    """The policies trained on the experts' data and the flow that relabels (the policies on
    the relabelled data follow from its rollouts: ``relabelled_entries``)."""
    return [zoo.entry("flow", seed)] + [
        zoo.entry(o, seed, zoo.QUALITY_DATA[d])
        for d in ("deterministic", "multimodal")
        for o in zoo.CORE
    ]


DET_STREAM, DET_ATTEMPTS, DET_DEMOS = 3, 400, 200
DATA_LABELS = {
    zoo.QUALITY_DATA["deterministic"]: "original",
    zoo.QUALITY_DATA["multimodal"]: "multimodal",
}
# Success as printed, flow vs regression (task not named): the original data, the relabelled.
PAPER = {"flow original": 0.78, "regression original": 0.58, "flow relabelled": 0.72,
         "regression relabelled": 0.64}  # fmt: skip


def relabel(
    policy, attempts: int = DET_ATTEMPTS, demos: int = DET_DEMOS, seed: int = 0,
    progress: bool = True,
) -> data.Dataset | None:  # fmt: skip
    """Appendix algorithm "Deterministic Dataset Generation": roll ``policy`` out at z = 0 from
    ``attempts`` fresh initial states (reset seeds of a stream of their own) and keep the first
    ``demos`` successes as demonstrations; ``None`` when fewer succeed."""
    seeds = [data.stream_seed(DET_STREAM, seed, i) for i in range(attempts)]
    r = common.rollout(
        policy, attempts, reset_seeds=seeds, noise="zero", trajectories=True, progress=progress
    )
    keep = np.flatnonzero(r["successes"])[:demos]
    if len(keep) < demos:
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
        meta={
            "style": "flow_z0_relabel",
            "seed": seed,
            "attempts": int(keep[-1]) + 1,
            "successes_of_all_attempts": int(np.sum(r["successes"])),
            "attempts_rolled_out": attempts,
        },  # fmt: skip
    )


def relabelled_path(seed: int) -> Path:
    return CACHE_DIR / "data" / f"flow_z0_relabel_seed{seed}_n{DET_DEMOS}.npz"


def relabelled_entries(seed: int, progress: bool = True) -> list[zoo.Entry]:
    """Regression, flow and MIP on seed ``seed``'s relabelled data, relabelling first when the
    data is not cached; empty when the z = 0 flow succeeds fewer than ``DET_DEMOS`` times."""
    path = relabelled_path(seed)
    if not path.exists():
        relabelled = relabel(zoo.load(zoo.entry("flow", seed)), seed=seed, progress=progress)
        if relabelled is None:
            return []
        data.save(relabelled, path)
    return [zoo.entry(o, seed, str(path)) for o in zoo.CORE]


def untrained(seed: int) -> list[str]:
    """The policies on seed ``seed``'s relabelled data that are not cached (they do not ship:
    the study relabels, then trains them), as labels; all three when the data is not cached."""
    path = relabelled_path(seed)
    if not path.exists():
        return [f"{o} (relabelled by flow seed {seed}; data not cached) seed {seed}"
                for o in zoo.CORE]  # fmt: skip
    return [e.label for e in relabelled_entries(seed, progress=False) if not zoo.is_cached(e)]


def key(e: zoo.Entry) -> dict:
    """``data`` (original, multimodal or relabelled) and ``method``."""
    which = DATA_LABELS.get(e.dataset, "relabelled")
    return {"data": which, "method": e.config.objective, "label": f"{e.config.objective} {which}"}


def run(*, seeds, jobs, episodes, out_dir, progress):
    out_dir = common.out_dir("deterministic", out_dir)
    experts = [e for s in seeds for e in needs(s) if e.dataset != zoo.DEFAULT_DATA]
    zoo.prepare([e for s in seeds for e in needs(s)], jobs, progress)
    relabelled, attempts = [], []
    for seed in seeds:
        mine = relabelled_entries(seed, progress)
        relabelled += mine
        relabelled_data = data.load(mine[0].dataset) if mine else None
        meta = relabelled_data.meta if mine else {}
        attempts.append({"seed": seed, "demos": relabelled_data.n_episodes if mine else 0,
                         "attempts_needed": meta.get("attempts", ""),
                         "successes": meta.get("successes_of_all_attempts", ""),
                         "attempts": DET_ATTEMPTS})  # fmt: skip
        print(f"z = 0 relabelling, seed {seed}: {attempts[-1]}", flush=True)
    report.write_csv(out_dir / "deterministic_relabel.csv", attempts)
    rows = common.evaluate_entries(experts + relabelled, jobs, episodes, progress, key)
    report.write_csv(out_dir / "deterministic_runs.csv", rows)
    summary = report.mean_std(rows, ("label",), ("score", "success"))
    summary = [s | {"paper_success": PAPER.get(s["label"], "")} for s in summary]
    report.write_csv(out_dir / "deterministic.csv", summary)
    paired = []
    for which in dict.fromkeys(r["data"] for r in rows):
        mine = [r for r in rows if r["data"] == which]
        paired += common.paired_rows(mine, "regression", "method", data=which)
    report.write_csv(out_dir / "deterministic_paired.csv", paired)
    common.outcome_bars(
        summary, rows, "label", out_dir / "deterministic.png",
        "expert data (200 demos) and the z = 0 relabelling", PAPER,
        "paper, task not named: original and relabelled data",
    )  # fmt: skip
    return rows


STUDY = Study(
    name="deterministic",
    summary="z = 0 relabelling; data styles",
    claims=("M2",),
    paper=PAPER,
    needs=needs,
    untrained=untrained,
    run=run,
)
