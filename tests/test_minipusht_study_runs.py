"""The zoo studies end to end on a tiny zoo: every policy a few-step, 8-channel U-Net trained on
two demonstrations of its style, one episode each. What is checked is the plumbing (which
policies, which rows, the paired differences against the right baseline, the columns the
results README reads), not the numbers."""

import csv

import pytest
import torch

from minipusht import data
from minipusht.policies import training, zoo
from minipusht.studies import (
    chunk,
    deterministic,
    loss,
    precision,
    quality,
    reduction,
    variants,
)

TINY = {"hidden": 8, "depth": 1, "steps": 4, "batch_size": 32, "ema": None}


@pytest.fixture
def tiny_zoo(tmp_path, monkeypatch, copy_demos):
    """``zoo.entry`` with ``TINY`` training on 2 demonstrations per expert style, a fresh cache."""
    torch.set_num_threads(1)
    monkeypatch.setattr(training, "CACHE_DIR", tmp_path / "cache")
    monkeypatch.setattr(training, "SHIPPED_DIR", tmp_path / "shipped")
    monkeypatch.setattr(deterministic, "CACHE_DIR", tmp_path / "cache")
    styles = {}
    for style in zoo.QUALITY_DATA:
        styles[style] = str(copy_demos(tmp_path / f"{style}.npz", style))
    real_entry, default = zoo.entry, zoo.DEFAULT_DATA

    def entry(objective, seed=0, dataset=default, **changes):
        dataset = styles["deterministic"] if dataset == default else dataset
        return real_entry(objective, seed, dataset, **(TINY | changes))

    monkeypatch.setattr(zoo, "entry", entry)
    monkeypatch.setattr(zoo, "QUALITY_DATA", styles)
    labels = {styles["deterministic"]: "original", styles["multimodal"]: "multimodal"}
    monkeypatch.setattr(deterministic, "DATA_LABELS", labels)
    return styles


def read(path) -> list[dict]:
    with open(path) as f:
        return list(csv.DictReader(f))


def test_variants_pairs_every_policy_with_mip(tiny_zoo, tmp_path):
    variants.STUDY(jobs=1, seeds=(0, 1), episodes=1, out_dir=tmp_path, progress=False)
    summary = read(tmp_path / "variants.csv")
    labels = [s["label"] for s in summary]
    assert "straight_flow NFE 9" in labels and "mip_nosup[printed]" in labels
    assert {"score_mean", "success_mean", "paper_tool_hang_success"} <= set(summary[0])
    assert {s["label"]: s["paper_tool_hang_success"] for s in summary}["mip_dagger"] == "0.64"
    paired = read(tmp_path / "variants_paired.csv")
    against = {b: {p["label"] for p in paired if p["baseline"] == b} for b, _ in variants.BASELINES}
    assert against["mip"] == set(labels) - {"mip"}, "C1: every policy against MIP"
    assert against["regression"] == set(labels) - {"regression"}, "C1: and against regression"
    assert against["mip_dagger"] == {"mip_dagger_obs"}, "C3: the Obs variant against its own"
    assert all(p["pairs"] == "2" for p in paired)
    assert {p["value"] for p in paired} == {"score", "success"}


def test_loss_pairs_each_norm_and_each_ordering(tiny_zoo, tmp_path):
    loss.STUDY(jobs=1, seeds=(0, 1), episodes=1, out_dir=tmp_path, progress=False)
    paired = read(tmp_path / "loss_paired.csv")
    norm = [(p["label"], p["baseline"]) for p in paired if p["comparison"] == "L1 - L2"]
    assert set(norm) == {(f"{o} L1", f"{o} L2") for o in zoo.CORE}
    under_l1 = {p["label"] for p in paired if p["comparison"] == "- regression L1"}
    assert under_l1 == {"flow L1", "mip L1"}


def test_reduction_trains_each_convention_and_pairs_theirs_with_ours(tiny_zoo, tmp_path):
    reduction.STUDY(jobs=1, seeds=(0, 1), episodes=1, out_dir=tmp_path, progress=False)
    runs = read(tmp_path / "reduction_runs.csv")
    assert {(r["label"], r["seed"]) for r in runs} == {
        (f"mip {r}", s) for r in reduction.REDUCTIONS for s in ("0", "1")
    }
    (paired,) = {(p["label"], p["baseline"], p["pairs"]) for p in read(
        tmp_path / "reduction_paired.csv")}  # fmt: skip
    assert paired == ("mip horizon_mean", "mip sum", "2")
    trained = {training.read_state(p)["config"]["loss_reduction"]
               for p in (tmp_path / "cache").glob("mip-*.pt")}  # fmt: skip
    assert trained == {"sum", "horizon_mean"}  # both conventions trained, not one twice


@pytest.mark.slow  # over 20 s: CI's --durations
def test_chunk_pairs_horizons_objectives_and_the_claim(tiny_zoo, tmp_path, monkeypatch):
    tiny_entry = zoo.entry
    # 16 channels: group norm needs more than one value per group on a single-action chunk
    monkeypatch.setattr(zoo, "entry", lambda *a, **kw: tiny_entry(*a, **kw, hidden=16))
    chunk.STUDY(jobs=1, seeds=(0, 1), episodes=1, out_dir=tmp_path, progress=False)
    summary = read(tmp_path / "chunk.csv")
    assert {(s["method"], s["horizon"]) for s in summary} == {
        (m, str(h)) for m in zoo.CORE for h in zoo.HORIZONS
    }
    paired = read(tmp_path / "chunk_paired.csv")
    comparisons = {p["comparison"] for p in paired}
    assert comparisons == {
        "minus chunk 16", "minus regression", "minus flow",
        "chunk length spread minus objective spread",
        "chunk length spread minus objective spread, chunks of 8 or more",
    }  # fmt: skip
    assert all(p["pairs"] == "2" for p in paired)
    assert (tmp_path / "chunk.png").exists()


def test_precision_pairs_with_mip_at_each_threshold(tiny_zoo, tmp_path):
    precision.STUDY(jobs=1, seeds=(0,), episodes=1, out_dir=tmp_path, progress=False)
    rows = read(tmp_path / "precision_runs.csv")
    assert {r["threshold"] for r in rows} == {str(t) for t in precision.THRESHOLDS}
    paired = read(tmp_path / "precision_paired.csv")
    assert {p["threshold"] for p in paired} == {str(t) for t in precision.THRESHOLDS}
    assert all(p["baseline"] == "mip" for p in paired)


def test_quality_pairs_gaps_costs_and_extra_costs(tiny_zoo, tmp_path):
    quality.STUDY(jobs=1, seeds=(0, 1), episodes=1, out_dir=tmp_path, progress=False)
    summary = read(tmp_path / "quality.csv")
    paper = {s["label"]: s["paper_tool_hang_success"] for s in summary}
    assert paper["mip deterministic"] == "0.71" and paper["flow noisy"] == "0.49"
    assert paper["mip multimodal"] == ""  # another style, not worse data: no paper number
    paired = read(tmp_path / "quality_paired.csv")
    kinds = {p["comparison"] for p in paired}
    assert kinds == {"minus regression", "minus deterministic data", "cost minus regression's"}
    costs = [p for p in paired if p["comparison"] == "cost minus regression's"]
    assert {p["style"] for p in costs} == {"multimodal", "noisy", "delayed"}
    # The cost of a style is the drop from the good data, recomputed here from the runs.
    runs = read(tmp_path / "quality_runs.csv")
    score = {(r["objective"], r["style"], r["seed"]): float(r["score"]) for r in runs}
    drop = [score["flow", "noisy", s] - score["flow", "deterministic", s] for s in ("0", "1")]
    wanted = ("minus deterministic data", "flow", "noisy", "score")
    (row,) = [
        p for p in paired if (p["comparison"], p["objective"], p["style"], p["value"]) == wanted
    ]
    assert float(row["diff"]) == pytest.approx(sum(drop) / 2, abs=1e-4)
    base = [score["regression", "noisy", s] - score["regression", "deterministic", s]
            for s in ("0", "1")]  # fmt: skip
    wanted = ("cost minus regression's", "flow", "noisy", "score")
    (row,) = [p for p in costs if (p["comparison"], p["objective"], p["style"], p["of"]) == wanted]
    assert float(row["diff"]) == pytest.approx((sum(drop) - sum(base)) / 2, abs=1e-4)


def test_deterministic_trains_on_the_relabelled_data(tiny_zoo, tmp_path, monkeypatch):
    """A tiny flow cannot succeed, so the relabelling is stood in for by expert demos; the
    study must then train the three objectives on that data and pair them per dataset."""
    stand_in = data.collect("deterministic", 2, seed=9, progress=False)
    monkeypatch.setattr(deterministic, "relabel", lambda policy, seed, progress: stand_in)
    deterministic.STUDY(jobs=1, seeds=(0,), episodes=1, out_dir=tmp_path, progress=False)
    runs = read(tmp_path / "deterministic_runs.csv")
    assert [(r["data"], r["method"]) for r in runs[-3:]] == [("relabelled", o) for o in zoo.CORE]
    assert read(tmp_path / "deterministic_relabel.csv")[0]["demos"] == "2"  # the stand-in's
    paired = read(tmp_path / "deterministic_paired.csv")
    assert {p["data"] for p in paired} == {"original", "multimodal", "relabelled"}
    summary = read(tmp_path / "deterministic.csv")
    assert {s["label"]: s["paper_success"] for s in summary}["flow relabelled"] == "0.72"


@pytest.fixture
def few_validation(monkeypatch):
    """Two held-out demonstrations instead of 20, for the studies that read validation error."""
    from minipusht.policies import probe

    monkeypatch.setattr(probe, "VALIDATION", ("deterministic", 2, 1000))


@pytest.mark.slow  # over 20 s: CI's --durations
def test_mean_action_pairs_each_noise_mode_with_gaussian(tiny_zoo, tmp_path):
    from minipusht.studies import mean_action

    mean_action.STUDY(jobs=1, seeds=(0, 1), episodes=1, out_dir=tmp_path, progress=False)
    summary = read(tmp_path / "mean_action.csv")
    assert [s["noise"] for s in summary] == list(mean_action.NOISE_MODES)
    assert {"score_mean", "success_mean"} <= set(summary[0])
    paired = read(tmp_path / "mean_action_paired.csv")
    assert {p["noise"] for p in paired} == {"zero", "mean"} and {p["pairs"] for p in paired} == {
        "2"
    }
    assert (tmp_path / "mean_action.png").exists()


def test_nfe_rows_every_method_at_its_nfes_and_pairs_with_one_call(
    tiny_zoo, few_validation, tmp_path
):
    from minipusht.studies import nfe

    nfe.STUDY(jobs=1, seeds=(0, 1), episodes=1, out_dir=tmp_path, progress=False)
    runs = read(tmp_path / "nfe_runs.csv")
    want = {(m, str(n)) for m, counts in nfe.NFES.items() for n in counts}
    assert {(r["method"], r["nfe"]) for r in runs} == want and len(runs) == 2 * len(want)
    summary = read(tmp_path / "nfe.csv")
    paper = {(s["method"], s["nfe"]): s["paper_tool_hang_success"] for s in summary}
    assert paper["mip", "2"] == "0.74" and paper["flow", "20"] == ""
    paired = read(tmp_path / "nfe_paired.csv")
    assert {(p["method"], p["nfe"]) for p in paired if p["comparison"] == "minus NFE 1"} == {
        (m, n) for m, n in want if n != "1"
    }
    assert {"nfe.png", "nfe_chunks.png"} <= {p.name for p in tmp_path.iterdir()}


def test_stabilise_pairs_against_rr_and_against_delta_zero(tiny_zoo, few_validation, tmp_path):
    from minipusht.studies import stabilise

    stabilise.STUDY(jobs=1, seeds=(0, 1), episodes=1, out_dir=tmp_path, progress=False)
    runs = read(tmp_path / "stabilise_runs.csv")
    assert len(runs) == 2 * len(stabilise.TWO_PASS) * len(stabilise.DELTAS)
    paired = read(tmp_path / "stabilise_paired.csv")
    kinds = {p["comparison"] for p in paired}
    assert kinds == {"minus RR", "minus delta 0"}
    assert {p["method"] for p in paired if p["comparison"] == "minus RR"} == {"mip", "tsd"}
    assert (tmp_path / "stabilise.png").exists()


def test_clusters_and_diversity_write_their_tables(tiny_zoo, tmp_path, monkeypatch):
    from minipusht.studies import clusters, diversity

    monkeypatch.setattr(clusters, "N_CLUSTER_STATES", 2)
    monkeypatch.setattr(clusters, "N_SAMPLES", 16)
    monkeypatch.setattr(clusters, "N_MC", 1)
    clusters.STUDY(jobs=1, seeds=(0, 1), out_dir=tmp_path, progress=False)
    written = {p.name for p in tmp_path.iterdir()}
    assert {"clusters.csv", "clusters_runs.csv", "clusters_paired.csv", "clusters.png"} <= written
    diversity.STUDY(jobs=1, seeds=(0, 1), episodes=2, out_dir=tmp_path, progress=False)
    runs = read(tmp_path / "diversity_runs.csv")
    assert {r["method"] for r in runs} >= {"expert", "regression", "mip", "flow z=0", "flow z=N"}
    assert (tmp_path / "diversity_paired.csv").exists() and (tmp_path / "diversity.png").exists()


def test_p1_goes_through_the_zoo_and_the_shared_closed_loop(tiny_zoo, tmp_path, monkeypatch):
    """P1 on the tiny zoo with chunks of 8: every policy it evaluates is one ``zoo.prepare``
    trained, every rollout re-plans after half the policy's chunk (4 here, not evaluate's
    default 8), ``--ship`` goes through ``zoo.ship`` (its size limit), and the files it writes
    have the columns of the committed ones (``minipusht/results/p1_*.csv``)."""
    from minipusht import report
    from minipusht.policies import evaluation
    from minipusht.studies import common, p1

    tiny_entry = zoo.entry
    monkeypatch.setattr(zoo, "entry", lambda *a, **kw: tiny_entry(*a, **kw, horizon=8))
    prepared, shipped, replans = [], [], []
    real_prepare, real_evaluate = zoo.prepare, evaluation.evaluate
    monkeypatch.setattr(zoo, "prepare", lambda e, *a: prepared.extend(e) or real_prepare(e, *a))
    monkeypatch.setattr(zoo, "ship", shipped.extend)

    def evaluate(policy, *args, **kwargs):
        replans.append((policy.horizon, kwargs["n_action"]))
        return real_evaluate(policy, *args, **kwargs)

    monkeypatch.setattr(evaluation, "evaluate", evaluate)
    objectives = ("regression", "flow")
    rows = p1.STUDY(seeds=(0, 1), episodes=1, objectives=objectives, ship=True, out_dir=tmp_path,
                    progress=False)  # fmt: skip
    wanted = p1.entries((0, 1), objectives)
    assert prepared == wanted and shipped == wanted
    assert [(r["objective"], r["seed"]) for r in rows] == [
        (o, s) for o in objectives for s in (0, 1)
    ]
    assert replans and set(replans) == {(8, 4)}  # two per policy: closed loop, then filmstrip
    for name in ("p1_runs.csv", "p1_summary.csv", "p1_paired.csv"):
        committed = read(report.RESULTS_DIR / name)
        assert list(read(tmp_path / name)[0]) == list(committed[0]), name
    paired = common.paired_rows(rows, "regression", "objective")
    assert [(p["objective"], p["value"]) for p in read(tmp_path / "p1_paired.csv")] == [
        (p["objective"], p["value"]) for p in paired
    ]
    assert {"p1.png", "p1_filmstrip.png", "p1_rollouts.gif"} <= {p.name for p in tmp_path.iterdir()}
