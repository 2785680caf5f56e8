"""The Push-T studies' measurement tools on tiny inputs: projections, perturbations, the
two-pass rewiring, nearest neighbours, routes, summaries, the zoo and the study CLI."""

import math

import numpy as np
import pytest
import torch

from minipusht import data, report, studies
from minipusht.env import PushTEnv, reset_state_of
from minipusht.policies import evaluation, probe, training, zoo
from minipusht.policies.chunk import ChunkPolicy, Normaliser, TrainConfig
from minipusht.policies.nearest_neighbour import NearestNeighbourPolicy
from minipusht.studies.clusters import gaussian_separation, separation
from minipusht.studies.diversity import route, winding
from minipusht.studies.lipschitz import measure
from minipusht.studies.stabilise import TWO_PASS, two_pass
from toyexp.plumbing.records import read_csv

SMALL = "deterministic_s0_n200"


@pytest.fixture(scope="module")
def demos():
    return probe.Demos.of(SMALL)


def untrained(objective: str, **changes) -> ChunkPolicy:
    """A randomly initialised policy (seeded): enough wherever the weights do not matter.
    Keypoint observations (18 numbers), to match the normaliser below."""
    config = TrainConfig(objective=objective, hidden=16, depth=1, obs="keypoints", **changes)
    torch.manual_seed(0)
    net = ChunkPolicy.build_net(config)
    obs = Normaliser(np.zeros(18), np.full(18, 512.0))
    return ChunkPolicy(config, net, obs, Normaliser(np.zeros(2), np.full(2, 512.0)))


def test_off_manifold_norm_is_the_distance_to_the_span():
    rng = np.random.default_rng(0)
    basis = rng.normal(size=(5, 3, 8))  # (B, k, D)
    inside = np.einsum("bk,bkd->bd", rng.normal(size=(5, 3)), basis)
    np.testing.assert_allclose(probe.off_manifold_norm(inside, basis), 0, atol=1e-9)
    # An orthogonal offset of length 2 adds exactly 2.
    q, _ = np.linalg.qr(basis[0].T, mode="complete")
    out = inside[:1] + 2 * q[:, 3]
    np.testing.assert_allclose(probe.off_manifold_norm(out, basis[:1]), [2.0], rtol=1e-9)
    # k >= D spans everything: the reason k must stay well below the chunk's 32 dimensions.
    full = rng.normal(size=(2, 8, 8))
    np.testing.assert_allclose(probe.off_manifold_norm(rng.normal(size=(2, 8)), full), 0, atol=1e-8)


@pytest.mark.parametrize("seed", range(40))
def test_off_manifold_norm_with_repeated_neighbours_is_the_distance_to_their_span(seed):
    """Nearest training chunks can repeat (the same demonstration step found twice), so ``A`` is
    rank-deficient: the norm is still the distance to the span of the distinct chunks, computed
    here from an orthonormal basis of them. (The QR solver ``gelsy`` misses it on a few of these
    40 draws, which ones varying from run to run; the SVD solver on none.)"""
    rng = np.random.default_rng(seed)
    distinct = rng.normal(size=(50, 3, 32)) * rng.uniform(0.1, 3, size=(50, 3, 1))  # (B, 3, D)
    neighbours = np.concatenate([distinct, distinct[:, rng.integers(0, 3, size=5)]], axis=1)
    pred = rng.normal(size=(50, 32))
    q = np.linalg.qr(distinct.transpose(0, 2, 1))[0]  # (B, D, 3)
    in_span = np.einsum("bdk,bk->bd", q, np.einsum("bdk,bd->bk", q, pred))
    truth = np.linalg.norm(pred - in_span, axis=1)
    # float64 least squares on an exactly rank-3 A: agreement far below 1e-9 relative
    np.testing.assert_allclose(probe.off_manifold_norm(pred, neighbours), truth, rtol=1e-9)


def test_inside_t_at_the_block_and_far_away():
    state = np.array([[50.0, 50.0, 256.0, 256.0, 0.3]])
    env = PushTEnv()
    env.reset(options={"reset_to_state": reset_state_of(state[0])})
    corners = env.keypoints()
    centre_of_bar = corners[:4].mean(0)
    points = np.array([[centre_of_bar, [10.0, 10.0]]])
    assert probe.inside_t(state, points).tolist() == [[True, False]]


def test_reset_state_of_recreates_an_observed_state():
    env = PushTEnv()
    obs, _ = env.reset(seed=3)
    again, _ = PushTEnv().reset(options={"reset_to_state": reset_state_of(obs)})
    np.testing.assert_allclose(again[:4], obs[:4], atol=1e-6)
    assert abs(np.angle(np.exp(1j * (again[4] - obs[4])))) < 1e-6


def test_success_threshold_sets_reward_and_termination():
    with pytest.raises(ValueError, match="success_threshold"):
        PushTEnv(success_threshold=1.5)
    env = PushTEnv(success_threshold=0.5)
    env.reset(seed=0)
    _, reward, terminated, _, info = env.step(np.array([50.0, 50.0]))
    assert reward == pytest.approx(min(info["coverage"] / 0.5, 1.0))
    assert terminated == (info["coverage"] > 0.5)


def test_critical_states_are_sorted_and_perturbations_are_feasible(demos):
    index, ambiguity = probe.critical_states(demos, n=5, candidates=300)
    assert len(index) == 5 and np.all(np.diff(ambiguity) <= 0) and ambiguity[-1] > 0
    zero = probe.perturbed_histories(demos, index[:2], n_perturb=3, eps=0.0)
    # eps = 0: every "perturbed" rollout is the nominal one (the env is deterministic).
    np.testing.assert_allclose(zero["perturbed"], zero["nominal"][:, None].repeat(3, 1))
    # The history keeps the demonstration's state as its older entry.
    np.testing.assert_allclose(zero["nominal"][:, 0], demos.steps["histories"][index[:2], -1])
    moved = probe.perturbed_histories(demos, index[:2], n_perturb=3, eps=0.5, seed=1)
    assert not np.allclose(moved["perturbed"], zero["perturbed"])


def test_feasible_perturbations_are_eta_in_each_action_coordinates_units(demos, monkeypatch):
    """The executed actions are ``unnormalise(a_bar + eta)`` with each coordinate's own mean
    and std: (executed - demonstrated) / eta is the std of x in x and of y in y."""
    executed = []
    real_make = probe.gym.make

    class Recording:
        def __init__(self):
            self.env = real_make(probe.ENV_ID).unwrapped

        def reset(self, **kwargs):
            return self.env.reset(**kwargs)

        def step(self, action):
            executed.append(np.array(action, dtype=float))
            return self.env.step(action)

        def close(self):
            self.env.close()

    fake = type("Made", (), {"unwrapped": Recording()})()
    monkeypatch.setattr(probe.gym, "make", lambda *args, **kwargs: fake)
    out = probe.perturbed_histories(demos, np.array([10, 20]), n_perturb=5, eps=0.3, seed=2)
    executed = np.array(executed).reshape(2, 6, 2)
    ratio = (executed[:, 1:] - out["action"][:, None]) / out["eta"]  # (S, P, 2)
    # the env step clips actions to its box; these states' actions stay inside it
    np.testing.assert_allclose(ratio, np.broadcast_to(demos.act_z.std, ratio.shape), rtol=1e-9)
    assert abs(demos.act_z.std[0] - demos.act_z.std[1]) > 1e-3  # the two scales differ here


def test_critical_states_have_near_neighbours_with_distant_chunks(demos):
    """The chosen states are ambiguous, not merely isolated: every one has its neighbours (other
    demonstrations) within ``probe.NEAR`` in agent position, block position and angle, and a
    chunk spread above the typical step's; the figures are recomputed here by hand."""
    index, ambiguity = probe.critical_states(demos, n=10, candidates=2000)
    rows = probe.describe_critical_states(demos, index, candidates=2000)
    for row, amb in zip(rows, ambiguity, strict=True):
        assert row["ambiguity"] == pytest.approx(amb, abs=1e-3)
        assert row["ambiguity"] > row["median_ambiguity"]
        near = [row[c] for c in probe.NEAR_COLUMNS]
        assert all(d <= limit for d, limit in zip(near, probe.NEAR, strict=True)), row
    hood = probe.neighbourhoods(demos, index[:1])
    i, nb = index[0], hood["neighbours"][0]
    latest = demos.steps["histories"][:, -1]
    assert not np.isin(demos.steps["episode"][nb], demos.steps["episode"][i]).any()
    agent = np.linalg.norm(latest[nb, :2] - latest[i, :2], axis=-1).mean()
    assert rows[0]["neighbour_agent_px"] == pytest.approx(agent, abs=0.05)  # rounded to 0.1 px
    end = np.linalg.norm(demos.steps["chunks"][nb, -1] - demos.steps["chunks"][i, -1], axis=-1)
    assert rows[0]["chunk_end_apart_px"] == pytest.approx(end.mean(), abs=0.05)


def test_lipschitz_of_a_constant_policy(demos):
    class Constant:
        def predict(self, history, generator=None):
            return np.full((len(history), 16, 2), 256.0)

    probes = probe.perturbed_histories(demos, np.arange(3) * 50, n_perturb=4, eps=0.1)
    out = measure(Constant(), demos, probes)
    assert out["lipschitz_obs"] == 0.0  # no change of output at all
    # As printed, the constant's imitation error over ||eta|| remains: the flaw it documents.
    assert out["lipschitz_printed"] > out["imitation_error"] > 0


@pytest.mark.parametrize("objective", TWO_PASS)
def test_two_pass_at_zero_delta_is_the_objectives_own_sampler(objective, demos):
    policy = untrained(objective)
    history = demos.steps["histories"][:7]
    _, second = two_pass(
        policy, policy.encode_history(history), 0.0, torch.Generator().manual_seed(2)
    )
    expected = policy.predict(history, generator=torch.Generator().manual_seed(2))
    np.testing.assert_allclose(policy.decode_chunks(second, history), expected)


@pytest.mark.parametrize("objective", TWO_PASS)
def test_two_pass_perturbs_the_first_pass_by_delta_xi(objective, demos):
    """The first pass moves by delta * xi (xi drawn after the sampler's own z for TSD), and the
    second pass is the objective's sampler fed that perturbed first pass."""
    policy = untrained(objective)
    obs = policy.encode_history(demos.steps["histories"][:7])
    first, second = two_pass(policy, obs, 0.5, torch.Generator().manual_seed(2))
    plain, _ = two_pass(policy, obs, 0.0, torch.Generator().manual_seed(2))
    replay = torch.Generator().manual_seed(2)
    if objective == "tsd":
        torch.randn(first.shape, generator=replay)  # TSD's z
    # Same operations on the same numbers: exact.
    assert torch.equal(first, plain + 0.5 * torch.randn(first.shape, generator=replay))
    fed = policy.objective.sample(
        policy.net,
        obs,
        (policy.config.horizon, 2),
        generator=torch.Generator().manual_seed(2),
        perturb=lambda _: first,
    )
    assert torch.equal(second, fed)


def test_nearest_neighbour_policy_returns_the_demonstration_at_k_1(demos):
    knn = NearestNeighbourPolicy(demos, k=1)
    rows = np.array([5, 400, 9000])
    np.testing.assert_allclose(
        knn.predict(demos.steps["histories"][rows]), demos.steps["chunks"][rows]
    )


def test_winding_and_route():
    angles = np.linspace(0, 2 * np.pi, 100)
    circle = np.column_stack([np.cos(angles), np.sin(angles), 0 * angles, 0 * angles, 0 * angles])
    assert winding(circle, 99) == pytest.approx(2 * np.pi)
    assert winding(circle[::-1], 99) == pytest.approx(-2 * np.pi)
    assert [route(a) for a in (-3.0, 0.2, 3.0)] == ["clockwise", "none", "counter-clockwise"]


def test_separation_tells_two_clusters_from_one():
    rng = np.random.default_rng(0)
    blob = rng.normal(size=(256, 6))
    two = np.concatenate([blob[:128] - 4, blob[128:] + 4])
    assert separation(two) > 2 * gaussian_separation(blob)
    # One Gaussian blob scores about what its Gaussian reference scores.
    assert separation(blob) == pytest.approx(gaussian_separation(blob), rel=0.25)


def test_q_gap_reference_and_the_paired_cluster_measures():
    from minipusht.studies.clusters import paired, shuffled_q_gap

    rng = np.random.default_rng(1)
    labels = (rng.random(256) < 0.25).astype(int)
    q = rng.normal(size=256)
    # Labels unrelated to Q: the chance gap of a 64 / 192 split, ~ sqrt(1/64 + 1/192) * 0.8.
    assert 0.07 < shuffled_q_gap(q, labels) < 0.15
    assert shuffled_q_gap(q + 2 * labels, labels) < 0.15  # shuffling ignores the true split
    rows = [{"dataset": "d", "seed": s, "separation": 4.0 + s, "gaussian_separation": 2.0,
             "q_gap_in_std": 0.1, "q_gap_shuffled_in_std": 0.1 + 0.01 * s}
            for s in range(3) for _ in range(2)]  # fmt: skip
    out = {d["measure"]: d for d in paired(rows)}
    assert out["separation"]["diff"] == pytest.approx(3.0) and out["separation"]["pairs"] == 3
    assert out["separation"]["verdict"] == "better"  # better = the first measure is larger
    assert out["q_gap_in_std"]["diff"] == pytest.approx(-0.01)


def test_evaluate_from_start_states_with_a_first_chunk():
    policy = untrained("regression")
    start = np.array([[100.0, 100.0, 256.0, 256.0, 0.0]] * 2)
    chunk = np.tile(np.array([[200.0, 120.0]]), (2, 16, 1))
    r = evaluation.evaluate(
        policy,
        2,
        start_states=start,
        first_chunks=chunk,
        max_steps=8,
        trajectories=True,
        progress=False,
    )
    assert [len(s) for s in r["states"]] == [9, 9] and r["steps"].tolist() == [8, 8]
    np.testing.assert_allclose(r["actions"][0], chunk[0, :8])  # the given chunk ran first
    np.testing.assert_allclose(r["states"][0][0], start[0], atol=1e-6)


def test_mean_std_uses_the_standard_error_of_a_single_run():
    rows = [
        {"m": "a", "success": 0.5, "success_se": 0.05},
        {"m": "b", "success": 0.2},
        {"m": "b", "success": 0.4},
    ]
    a, b = report.mean_std(rows, ("m",), ("success",))
    assert a["success_std"] == 0.05 and a["error"].startswith("s.e.")
    assert b["success_mean"] == 0.3 and b["success_std"] == pytest.approx(0.1414, abs=1e-4)
    assert report.success_se(0.5, 100) == 0.05


def test_paired_differences_use_the_t_interval_over_seeds():
    """Differences 0.1, 0.2, 0.3 over 3 seeds: mean 0.2, sd 0.1, 95% t half-width
    t(0.975, 2) 0.1 / sqrt(3) = 0.2484, so "level"; a normal quantile (1.96) would give
    0.113 and call it "better". The pairing is by seed, not by row order."""
    rows = [
        {"objective": "regression", "seed": s, "score": v}
        for s, v in [(0, 0.5), (1, 0.6), (2, 0.4)]
    ]
    rows += [{"objective": "mip", "seed": s, "score": v} for s, v in [(2, 0.7), (0, 0.6), (1, 0.8)]]
    rows += [
        {"objective": "flow", "seed": s, "score": v} for s, v in [(0, 0.1), (1, 0.2), (2, 0.15)]
    ]
    mip, flow = report.paired_differences(rows, "regression")
    assert mip["objective"] == "mip" and mip["pairs"] == 3
    assert mip["value"] == "score" and mip["diff"] == pytest.approx(0.2, abs=1e-4)
    assert mip["low"] == pytest.approx(0.2 - 0.2484, abs=1e-4)
    assert mip["high"] == pytest.approx(0.2 + 0.2484, abs=1e-4)
    assert mip["verdict"] == "level"
    assert flow["verdict"] == "worse" and flow["high"] < 0  # -0.4, -0.4, -0.25
    # For an error, lower is better: the same differences read the other way round.
    _, flow_error = report.paired_differences(rows, "regression", lower_is_better=True)
    assert flow_error["verdict"] == "better" and flow_error["diff"] == flow["diff"]


def test_zoo_entries_are_valid_and_defaults_keep_the_shipped_keys():
    from toyexp.gcp import objectives

    with pytest.raises(ValueError, match="valid: p1, lipschitz"):
        studies.needs("nope")
    for study in studies.with_zoo():
        for e in studies.needs(study):
            module = objectives.get(e.config.objective)
            assert e.config.variant is None or e.config.variant in module.VARIANTS
            data.resolve(e.dataset)
            ChunkPolicy.build_net(e.config)  # e.g. a chunk the U-Net's levels cannot halve
    # A field added to TrainConfig at its default leaves the cache key (and so every
    # shipped checkpoint) unchanged.
    sha = data.load(training.DEFAULT_DATA).sha256
    for objective in zoo.P1_OBJECTIVES:
        found = training.find_checkpoint(TrainConfig(objective=objective), sha, 0)
        assert found is not None and found.parent == training.SHIPPED_DIR


@pytest.mark.parametrize(
    "argv, message",
    [
        (["zoo", "--study", "bogus"], "invalid choice: 'bogus'"),
        (["knn", "--episodes", "0"], "--episodes must be positive"),
    ],
)
def test_study_cli_bad_arguments_exit_2(argv, message, capsys):
    from minipusht.__main__ import main

    with pytest.raises(SystemExit) as exit_info:
        main(argv)
    assert exit_info.value.code == 2
    assert message in capsys.readouterr().err


@pytest.mark.slow  # about 20 s: CI's --durations
def test_lipschitz_and_off_manifold_studies_write_their_results(tmp_path, monkeypatch):
    """Both studies end to end on the shipped seed-0 policies, shrunk to a few states."""
    from minipusht.studies import lipschitz, off_manifold

    monkeypatch.setattr(lipschitz, "N_STATES", 3)
    monkeypatch.setattr(lipschitz, "N_PERTURB", 2)
    monkeypatch.setattr(lipschitz, "EPSILONS", (0.1,))
    rows = lipschitz.STUDY(jobs=1, out_dir=tmp_path, progress=False)
    assert [r["method"] for r in rows] == ["regression", "flow", "mip"]
    assert all(r["lipschitz_obs"] > 0 for r in rows)
    monkeypatch.setattr(off_manifold, "N_STATES", 3)
    monkeypatch.setattr(off_manifold, "N_PERTURB", 2)
    monkeypatch.setattr(off_manifold.probe, "VALIDATION", ("deterministic", 1, 1000))
    rows = off_manifold.STUDY(jobs=1, episodes=2, out_dir=tmp_path, progress=False)
    assert len(rows) == 7  # five objectives, flow at three NFEs
    # More neighbours span more: the norm can only shrink as k grows.
    assert all(r["off_manifold_k2"] >= r["off_manifold_k4"] >= r["off_manifold_k8"] for r in rows)
    written = {p.name for p in tmp_path.iterdir()}
    assert {"lipschitz.csv", "lipschitz.png", "off_manifold.csv", "off_manifold.png"} <= written
    paired = read_csv(tmp_path / "off_manifold_paired.csv")
    assert {r["label"] for r in paired} == {
        "regression", "flow NFE 1", "flow NFE 3", "flow NFE 9", "straight_flow",
        "residual_regression",
    }  # fmt: skip
    assert {r["value"] for r in paired} >= {"off_manifold_k4", "validation_mse", "score"}


def test_knn_study_writes_its_results(tmp_path, monkeypatch):
    from minipusht.studies import knn

    monkeypatch.setattr(knn.zoo, "HORIZONS", (8,))
    rows = knn.STUDY(jobs=1, episodes=3, out_dir=tmp_path, progress=False)
    assert [r["method"] for r in rows] == [
        "knn (k=5), all demos",
        "knn (k=5), a third of the demos",
    ]
    assert rows[0]["horizon"] == 8 and all(0 <= r["success"] <= 1 for r in rows)
    assert (tmp_path / "knn.png").exists()
    assert not (tmp_path / "knn_versus_learned.csv").exists()  # no chunk study to compare with


def test_knn_versus_learned_subtracts_the_all_demos_lookup(tmp_path):
    """Hand-built rows: the learned flow beats the lookup by 0.3 + 0.01 * seed at chunk 8, so
    the difference is 0.31 with an interval around it; a chunk length the lookup did not run
    (16) is left out."""
    from minipusht.studies import knn

    lookup = [{"method": knn.LOOKUP, "horizon": 8, "seed": "", "score": 0.5, "success": 0.2},
              {"method": "knn (k=5), a third of the demos", "horizon": 8, "seed": 0,
               "score": 0.1, "success": 0.0}]  # fmt: skip
    learned = [{"method": "flow", "horizon": h, "seed": s, "score": 0.8 + 0.01 * s,
                "success": 0.2} for h in (8, 16) for s in range(3)]  # fmt: skip
    report.write_csv(tmp_path / "chunk_runs.csv", learned)
    out = knn.versus_learned(lookup, tmp_path / "chunk_runs.csv")
    (score,) = [d for d in out if d["value"] == "score"]
    assert score["horizon"] == 8 and score["pairs"] == 3 and score["baseline"] == knn.LOOKUP
    assert score["diff"] == pytest.approx(0.31) and score["low"] < 0.31 < score["high"]
    assert score["verdict"] == "better"
    (success,) = [d for d in out if d["value"] == "success"]
    assert success["diff"] == pytest.approx(0.0)


def test_subsets_are_the_episodes_asked_for_and_thirds_are_disjoint():
    ds = data.load(SMALL)
    sub = data.subset(ds, [3, 0])
    episodes, picked = list(ds.episodes()), list(sub.episodes())
    assert sub.n_episodes == 2 and sub.sha256 not in ("", ds.sha256)
    for (states, actions), e in zip(picked, (3, 0), strict=True):
        np.testing.assert_array_equal(states, episodes[e][0])
        np.testing.assert_array_equal(actions, episodes[e][1])
    thirds = [set(data.subset(ds, range(s, ds.n_episodes, 3)).reset_seeds) for s in range(3)]
    assert sum(map(len, thirds)) == ds.n_episodes and not (
        thirds[0] & thirds[1] | thirds[1] & thirds[2]
    )


@pytest.mark.parametrize("name", studies.NAMES)
def test_a_default_study_run_cannot_write_into_the_committed_results(name, monkeypatch):
    """Unless told ``--out``, every study writes to outputs/minipusht/<name>/: the committed
    minipusht/results changes only when named. Checked both ways in, the command line and a
    plain ``run()``, at the point where the study resolves its folder (nothing runs)."""
    from minipusht.__main__ import build_parser, out_dir_of
    from minipusht.studies import common

    expected = (report.OUTPUTS_DIR / name).resolve()
    committed = report.RESULTS_DIR.resolve()
    args = build_parser().parse_args([name])
    assert out_dir_of(args).resolve() == expected
    given = build_parser().parse_args([name, "--out", str(report.RESULTS_DIR)])
    assert out_dir_of(given).resolve() == committed  # the explicit way in still works

    class Resolved(Exception):
        pass

    def stop(study, out=None):
        raise Resolved(study, resolve(study, out))

    def no_training(*args, **kwargs):
        raise AssertionError(f"{name} trains or loads before it resolves its results folder")

    resolve = common.out_dir
    monkeypatch.setattr(common, "out_dir", stop)
    monkeypatch.setattr(zoo, "prepare", no_training)
    monkeypatch.setattr(zoo, "load", no_training)
    with pytest.raises(Resolved) as got:
        studies.get(name)()
    study, path = got.value.args
    assert study == name
    assert path.resolve() == expected and not path.resolve().is_relative_to(committed)


def test_a_study_command_records_its_run_beside_its_results(tmp_path, monkeypatch, capsys):
    from minipusht.__main__ import main

    monkeypatch.setattr(zoo, "HORIZONS", (8,))
    main(["knn", "--episodes", "1", "--out", str(tmp_path), "--quiet"])
    lines = (tmp_path / "knn_run.txt").read_text().splitlines()
    assert lines[0] == f"python -m minipusht knn --episodes 1 --out {tmp_path} --quiet"
    assert lines[1].startswith("git commit ") and lines[2] == "seeds 0"
    assert lines[3].startswith("wall time ")
    assert {"knn.csv", "knn_runs.csv", "knn.png"} <= {p.name for p in tmp_path.iterdir()}


def test_parallel_evaluation_gives_the_serial_rows_in_entry_order():
    """``--jobs 2`` evaluates entries in worker processes: same rows, same order as one job
    (every draw is seeded by the reset states, so equal, not just close)."""
    from minipusht.studies import common, variants

    entries = [zoo.entry("straight_flow", 0), zoo.entry("regression", 0)]
    serial = common.evaluate_entries(entries, 1, 2, False, common.method_key, variants.evals)
    parallel = common.evaluate_entries(entries, 2, 2, False, common.method_key, variants.evals)
    assert [r["method"] for r in serial] == ["straight_flow"] * 3 + ["regression"]
    assert parallel == serial


def test_zoo_ship_copies_checkpoints_within_the_size_limit(tmp_path, monkeypatch):
    cache, shipped = tmp_path / "cache", tmp_path / "shipped"
    cache.mkdir()
    (cache / "a.pt").write_bytes(b"x" * 1000)
    monkeypatch.setattr(zoo, "SHIPPED_DIR", shipped)
    monkeypatch.setattr(zoo, "find_checkpoint", lambda config, sha, seed: cache / "a.pt")
    entries = [zoo.entry("regression", 0)]
    monkeypatch.setattr(zoo, "SHIP_LIMIT_MB", 0.0005)  # 500 bytes: too small for one file
    with pytest.raises(ValueError, match="limit"):
        zoo.ship(entries)
    assert not shipped.exists()
    monkeypatch.setattr(zoo, "SHIP_LIMIT_MB", 40)
    assert zoo.ship(entries) == [shipped / "a.pt"]
    assert (shipped / "a.pt").read_bytes() == b"x" * 1000
    monkeypatch.setattr(zoo, "find_checkpoint", lambda config, sha, seed: None)
    with pytest.raises(ValueError, match="not trained"):
        zoo.ship(entries)


def test_nfe_paired_subtracts_nfe_one_per_method_and_seed():
    """Hand-built rows: MIP's second pass adds 0.2 + 0.01 * seed to the score and lowers the
    validation MSE (better, since lower is better); regression has one NFE, so no row."""
    from minipusht.studies import nfe

    rows = [{"method": "mip", "nfe": n, "seed": s, "score": 0.5 + (n - 1) * (0.2 + 0.01 * s),
             "success": 0.3, "validation_mse": 0.05 - 0.01 * (n - 1), "waypoints_in_t": 0.2}
            for n in (1, 2) for s in range(3)]  # fmt: skip
    rows += [{"method": "regression", "nfe": 1, "seed": s, "score": 0.9, "success": 0.5,
              "validation_mse": 0.02, "waypoints_in_t": 0.2} for s in range(3)]  # fmt: skip
    rows += [r | {"nfe": 3, "score": r["score"] + 0.001 * (r["seed"] - 1)} for r in rows
             if r["method"] == "mip" and r["nfe"] == 2]  # fmt: skip
    out = {(d["method"], d["value"], d["nfe"], d["comparison"]): d for d in nfe.paired(rows)}
    assert {m for m, *_ in out} == {"mip"}
    score = out["mip", "score", "2", "minus NFE 1"]
    assert score["baseline"] == "1" and score["diff"] == pytest.approx(0.21)
    assert score["verdict"] == "better"
    assert out["mip", "validation_mse", "2", "minus NFE 1"]["verdict"] == "better"
    assert out["mip", "success", "2", "minus NFE 1"]["verdict"] == "level"
    third = out["mip", "score", "3", "minus the NFE before"]  # 3 adds -0.001 / 0 / +0.001
    assert third["baseline"] == "2" and third["verdict"] == "level"
    assert out["mip", "score", "3", "minus NFE 1"]["diff"] == pytest.approx(0.21)


def test_stabilise_paired_against_rr_and_against_no_perturbation():
    """Hand-built rows: RR's score falls by 0.1 per unit of delta (with seed jitter), MIP's does
    not move; MIP minus RR at delta 1 is +0.1, RR minus itself at delta 0 is -0.1 (worse)."""
    from minipusht.studies import stabilise

    rows = [{"method": m, "delta": d, "seed": s, "second_pass_mse": 0.02 + d,
             "score": 0.9 - (0.1 * d if m == "residual_regression" else 0) + 0.001 * s * d}
            for m in stabilise.TWO_PASS for d in stabilise.DELTAS for s in range(3)]  # fmt: skip
    out = stabilise.paired(rows)
    key = {(d["comparison"], d["method"], str(d["delta"]), d["value"]): d for d in out}
    assert key["minus RR", "mip", "1.0", "score"]["diff"] == pytest.approx(0.1)
    assert key["minus RR", "mip", "1.0", "score"]["verdict"] == "better"
    assert key["minus delta 0", "residual_regression", "1.0", "score"]["verdict"] == "worse"
    assert key["minus delta 0", "mip", "1.0", "score"]["diff"] == pytest.approx(0.001)
    assert key["minus delta 0", "mip", "1.0", "second_pass_mse"]["verdict"] == "worse"


def test_wilson_and_bootstrap_intervals():
    """Wilson's interval for 5 of 10 is [0.237, 0.763] (the textbook value); for 0 of 100 it
    starts at 0 and does not collapse. The bootstrap of three seeds lies within their range,
    is the same for the same seed, and is a point for equal values."""
    assert report.wilson_interval(5, 10) == pytest.approx((0.2366, 0.7634), abs=1e-4)
    low, high = report.wilson_interval(0, 100)
    assert low == pytest.approx(0.0, abs=1e-12) and 0.02 < high < 0.05
    interval = report.bootstrap_mean_interval([0.8, 0.9, 1.0])
    assert 0.8 <= interval[0] < 0.9 < interval[1] <= 1.0
    assert interval == report.bootstrap_mean_interval([0.8, 0.9, 1.0])
    assert report.bootstrap_mean_interval([0.5, 0.5, 0.5]) == pytest.approx((0.5, 0.5))
    rows = [{"m": "a", "seed": s, "score": 0.8 + 0.1 * s, "success": 0.5, "episodes": 10}
            for s in range(3)]  # fmt: skip
    (summary,) = report.mean_std(rows, ("m",), ("score", "success"))  # adds the intervals
    assert summary["success_ci_low"] == pytest.approx(
        report.wilson_interval(15, 30)[0], abs=1e-4
    )  # pooled over the three seeds' 30 episodes
    assert summary["score_ci_low"] < summary["score_mean"] < summary["score_ci_high"]


def test_zoo_list_reports_each_recorded_training_time_machine_and_their_total(
    tmp_path, monkeypatch, capsys
):
    """P1's five policies for seeds 0 and 1, seed 0's with checkpoints recording an hour of
    training each, regression's also the machine that trained it: the list says which are
    cached, with their minutes and machine, totals 5 h and counts the four without a machine."""
    from minipusht.__main__ import main

    bare, recorded = tmp_path / "bare.pt", tmp_path / "recorded.pt"
    torch.save({"train_seconds": 3600.0, "config": {}, "weights": {}}, bare)  # a checkpoint's keys
    machine = {"cpu": "AMD EPYC", "cpu_isa": "AVX512", "kernel_isa": "AVX2", "torch_threads": 1}
    torch.save({"train_seconds": 3600.0, "config": {}, "weights": {}, "machine": machine}, recorded)
    seed0 = zoo.entry("regression", 0)
    monkeypatch.setattr(zoo, "find_checkpoint", lambda c, sha, seed: None if seed else (
        recorded if c.objective == "regression" else bare))  # fmt: skip
    assert (
        zoo.train_seconds(seed0) == 3600.0 and zoo.train_seconds(zoo.entry("regression", 1)) is None
    )
    main(["zoo", "--study", "p1", "--seeds", "0", "1", "--list"])
    lines = capsys.readouterr().out.splitlines()
    assert f"cached   60.0 min  {seed0.label}  (AMD EPYC AVX2, 1 thread)" in lines
    flow0 = zoo.entry("flow", 0)
    assert f"cached   60.0 min  {flow0.label}  (machine not recorded)" in lines
    assert "missing            regression seed 1" in lines
    total = lines[-1]
    assert total.startswith("5 cached, 5 missing") and "record 5.0 h of training" in total
    assert total.endswith("4 of them do not record the machine that trained them")


def test_zoo_list_counts_the_policies_a_study_trains_beyond_the_zoo(tmp_path, monkeypatch, capsys):
    """M2 trains its relabelled-data policies itself (they do not ship): without them cached,
    ``zoo --list`` (which the claims check reads before a cheap rerun) must call them missing,
    not report the study as fully trained; cached, they are not listed."""
    from minipusht.__main__ import main
    from minipusht.studies import deterministic

    monkeypatch.setattr(zoo, "is_cached", lambda e: True)  # every zoo policy of the study
    monkeypatch.setattr(zoo, "trained", lambda e: {"train_seconds": 60.0, "machine": None})
    monkeypatch.setattr(deterministic, "relabelled_path", lambda seed: tmp_path / f"{seed}.npz")
    main(["zoo", "--study", "deterministic", "--seeds", "0", "--list"])
    lines = capsys.readouterr().out.splitlines()
    missing = [line for line in lines if line.startswith("missing")]
    assert len(missing) == 3 and all("relabelled by flow seed 0" in line for line in missing)
    assert lines[-1].startswith("7 cached, 3 missing")
    (tmp_path / "0.npz").touch()  # the relabelled data, and (is_cached) its policies, cached
    monkeypatch.setattr(deterministic, "relabelled_entries", lambda seed, progress: [
        zoo.entry(o, seed, str(tmp_path / "0.npz")) for o in zoo.CORE])  # fmt: skip
    main(["zoo", "--study", "deterministic", "--seeds", "0", "--list"])
    lines = capsys.readouterr().out.splitlines()
    assert not [line for line in lines if line.startswith("missing")]
    assert lines[-1].startswith("7 cached, 0 missing")


def test_zoo_checksums_a_dataset_once_until_its_file_changes(tmp_path, monkeypatch):
    """Listing many entries of one dataset loads and verifies it once; the same path rewritten
    with other demonstrations gives the new checksum, not the remembered one."""
    path = tmp_path / "demos.npz"
    first = data.save(data.collect("deterministic", 2, seed=3, progress=False), path)
    loads = []
    real_load = data.load
    monkeypatch.setattr(data, "load", lambda name: loads.append(name) or real_load(name))
    entries = [zoo.entry(o, 0, str(path)) for o in zoo.P1_OBJECTIVES]
    assert not any(zoo.is_cached(e) for e in entries) and len(loads) == 1
    assert zoo.dataset_sha256(str(path)) == first and len(loads) == 1
    second = data.save(data.collect("deterministic", 3, seed=4, progress=False), path)
    assert second != first and zoo.dataset_sha256(str(path)) == second


def test_p1_summary_carries_95_percent_intervals_when_rows_record_their_episodes():
    """Three seeds of one objective, 100 episodes each: success 0.5, 0.6, 0.7 pooled is 180 of
    300, whose Wilson interval is computed by hand here; the score's bootstrap interval lies
    within the seeds' range. Rows without ``episodes`` get no interval columns."""
    from minipusht.studies import p1

    rows = [{"objective": "mip", "seed": s, "success": p, "score": 0.8 + p / 10, "episodes": 100,
             "train_seconds": 60.0} for s, p in enumerate((0.5, 0.6, 0.7))]  # fmt: skip
    (summary,) = p1.summarise(rows)
    z, n, p = 1.959964, 300, 0.6
    centre = (p + z * z / (2 * n)) / (1 + z * z / n)
    half = z * math.sqrt(p * (1 - p) / n + z * z / (4 * n * n)) / (1 + z * z / n)
    assert summary["success_ci_low"] == pytest.approx(centre - half, abs=1e-4)
    assert summary["success_ci_high"] == pytest.approx(centre + half, abs=1e-4)
    assert 0.85 <= summary["score_ci_low"] < summary["score_ci_high"] <= 0.87
    bare = p1.summarise([{k: v for k, v in r.items() if k != "episodes"} for r in rows])
    assert not set(p1.INTERVALS) & set(bare[0])


def test_bar_and_line_figures_draw_the_95_percent_interval_they_are_given():
    """A three-seed summary's bars get one band from score_ci_low to score_ci_high; its lines
    a shaded band and a "95% interval" legend entry; a one-seed summary gets neither."""
    rows = [{"method": "mip", "seed": s, "success": p, "score": 0.8 + p / 10, "episodes": 100}
            for s, p in enumerate((0.5, 0.6, 0.7))]  # fmt: skip
    summary = report.mean_std(rows, ("method",), ("score", "success"))
    fig, (bar_ax, line_ax) = report.figure(1, 2)
    report.bars(bar_ax, ["mip"], summary, "score")
    ((start, end),) = bar_ax.collections[-1].get_segments()
    assert tuple(start) == (0, summary[0]["score_ci_low"])
    assert tuple(end) == (0, summary[0]["score_ci_high"])
    report.errorbar_lines(line_ax, [s | {"x": 1} for s in summary], "x", "score", "method", ["mip"])
    assert "95% interval" in line_ax.get_legend_handles_labels()[1]
    one_seed = [s | {"n": 1} for s in summary]
    assert report.has_intervals(summary, "score") and not report.has_intervals(one_seed, "score")
    fig, ax = report.figure()
    report.bars(ax, ["mip"], one_seed, "score")
    # the std error bars are a collection too: the one-seed axes has one fewer, no band
    assert len(ax.collections) == len(bar_ax.collections) - 1 and ax.get_xlabel() == ""


@pytest.mark.parametrize("name", studies.NAMES)
def test_a_study_command_is_built_from_its_declaration_alone(name):
    """The command's defaults are the ``Study``'s, ``run`` takes exactly the keywords the
    declaration gives it (so no option is offered that the study ignores, and none that it
    takes is missing), ``--episodes`` only where it runs episodes, and ``--scheduler`` only
    where it trains through the zoo."""
    import inspect

    from minipusht.__main__ import build_parser

    study = studies.get(name)
    args = build_parser().parse_args([name])
    parameters = inspect.signature(study.run).parameters
    assert set(parameters) == set(study.defaults())
    assert all(p.default is inspect.Parameter.empty for p in parameters.values())  # declared once
    assert (tuple(args.seeds), args.jobs) == (study.seeds, study.jobs)
    assert getattr(args, "episodes", None) == study.episodes
    assert hasattr(args, "scheduler") == (study.needs is not None)
    for option in study.options:
        assert option.value(getattr(args, option.dest)) == option.value(option.default)


def test_a_study_refuses_an_option_it_does_not_take():
    with pytest.raises(TypeError, match="takes no episodes"):
        studies.get("lipschitz")(episodes=3)


def test_a_study_that_only_reads_records_no_run(tmp_path, capsys):
    """``recipe --table`` prints the committed search as a table and writes nothing."""
    from minipusht.__main__ import main

    (tmp_path / "recipe_runs.csv").write_bytes(
        (report.RESULTS_DIR / "recipe_runs.csv").read_bytes()
    )
    main(["recipe", "--table", "--out", str(tmp_path)])
    assert capsys.readouterr().out.startswith("|")
    assert sorted(p.name for p in tmp_path.iterdir()) == ["recipe_runs.csv"]


def test_a_study_that_only_reads_reads_a_folder_a_run_holds(tmp_path, capsys):
    """A search still running holds its folder; ``--table`` reads it all the same."""
    from minipusht.__main__ import main
    from toyexp.plumbing import files

    (tmp_path / "recipe_runs.csv").write_bytes(
        (report.RESULTS_DIR / "recipe_runs.csv").read_bytes()
    )
    with files.hold(tmp_path):
        main(["recipe", "--table", "--out", str(tmp_path)])
    assert capsys.readouterr().out.startswith("|")
