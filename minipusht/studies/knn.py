"""Claim P3: a nearest-neighbour (VINN-style) policy is far worse on precise tasks.

    python -m minipusht knn                              # all 1000 demos and one third
    python -m minipusht knn --seeds 0 1 2 --out minipusht/results   # the committed results

``NearestNeighbourPolicy`` (k = 5) at every chunk length of ``zoo.HORIZONS``, executing half of
each chunk, on the P1 evaluation states (``common``). The lookup has no training seed, so its
spread is measured over demonstrations instead: seed ``s`` looks up in the disjoint third
``s::3`` of the shipped 1000 demonstrations, beside one lookup in all of them.

``knn_versus_learned.csv`` compares the lookup in all demonstrations with the policies learned
from the same demonstrations at the same chunk length (``versus_learned``): the chunk-length
study's (P4) regression, flow and MIP, read from ``chunk_runs.csv`` in the same folder (run
``chunk`` first; without it the comparison is skipped).
"""

from __future__ import annotations

from minipusht import data, report
from minipusht.policies import probe, zoo
from minipusht.policies.nearest_neighbour import NearestNeighbourPolicy
from minipusht.policies.training import DEFAULT_DATA
from minipusht.studies import Study, common
from toyexp.plumbing.records import read_csv

PAPER = {1: 0.00, 8: 0.04, 16: 0.12, 32: 0.02}  # Tool-Hang success by chunk length
SUBSETS = 3  # seed s uses demonstrations s, s + 3, s + 6, ...
LOOKUP = "knn (k=5), all demos"


def needs(seed: int) -> list[zoo.Entry]:
    return []  # no training: the demonstrations are the policy


def run(*, seeds, jobs, episodes, out_dir, progress):
    """No training: the policy is the shipped demonstrations (all of them, and the disjoint
    third ``seed::SUBSETS`` for each of ``seeds``)."""
    out_dir = common.out_dir("knn", out_dir)
    full = data.load(DEFAULT_DATA)
    thirds = {s: data.subset(full, range(s % SUBSETS, full.n_episodes, SUBSETS)) for s in seeds}
    lookups = [("all demos", "", full)] + [
        ("a third of the demos", s, ds) for s, ds in thirds.items()
    ]
    rows = []
    for horizon in zoo.HORIZONS:
        for label, seed, ds in lookups:
            policy = NearestNeighbourPolicy(probe.Demos.of(ds, horizon=horizon))
            rows.append(
                {"method": f"knn (k=5), {label}", "horizon": horizon, "seed": seed}
                | common.closed_loop(policy, episodes)
            )
            print(rows[-1], flush=True)
    summary = common.write_tables("knn", rows, out_dir, ("method", "horizon"))
    methods = list(dict.fromkeys(r["method"] for r in rows))
    learned = out_dir / "chunk_runs.csv"
    if learned.exists():
        report.write_csv(out_dir / "knn_versus_learned.csv", versus_learned(rows, learned))
    else:
        print(f"no {learned}: run python -m minipusht chunk first to compare with learned policies")
    common.horizon_lines(summary, out_dir / "knn.png", "nearest-neighbour policy", methods,
                         PAPER, "paper, Tool-Hang success (VINN)")  # fmt: skip
    return rows


def versus_learned(rows: list[dict], chunk_runs) -> list[dict]:
    """Per chunk length and learned method of ``chunk_runs`` (a P4 ``chunk_runs.csv``): the
    learned policy minus the lookup in all demonstrations, in score and success, with a 95%
    interval over the learned policy's seeds (``report.paired_differences``). The lookup is one
    deterministic policy, so it enters as a constant: its own episode noise (binomial s.e.
    ~0.05 in success over 100 episodes) is not in the interval."""
    lookup = {r["horizon"]: r for r in rows if r["seed"] == ""}
    learned = [r for r in read_csv(chunk_runs) if int(r["horizon"]) in lookup]
    out = []
    for horizon, base in lookup.items():
        mine = [r | {"label": r["method"]} for r in learned if int(r["horizon"]) == horizon]
        mine += [base | {"label": LOOKUP, "seed": r["seed"]} for r in mine]
        for value in ("score", "success"):
            diffs = report.paired_differences(mine, LOOKUP, value, by="label")
            out += [d | {"horizon": horizon} for d in diffs]
    return out


STUDY = Study(
    name="knn",
    summary="VINN-style nearest-neighbour policy",
    claims=("P3",),
    paper=PAPER,
    needs=needs,
    run=run,
)
