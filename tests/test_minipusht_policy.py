"""Chunked policies: sample construction, frames, checkpoints, a tiny train + eval end to end."""

from dataclasses import asdict, field, make_dataclass
from pathlib import Path

import numpy as np
import pytest
import torch

from minipusht import data
from minipusht.env import PushTEnv
from minipusht.policies import evaluation, training
from minipusht.policies.chunk import (
    FIRST_FIELDS,
    ChunkPolicy,
    TrainConfig,
    chunk_indices,
    features,
    from_block_frame,
    make_samples,
    to_block_frame,
)


def test_keypoint_features_match_the_env():
    env = PushTEnv(obs_type="keypoints")
    obs, _ = env.reset(seed=4)
    state_env = PushTEnv()
    state_obs, _ = state_env.reset(seed=4)
    np.testing.assert_allclose(features(state_obs, "keypoints"), obs, atol=1e-9)


def test_block_frame_round_trip():
    rng = np.random.default_rng(0)
    states = np.column_stack([rng.uniform(0, 512, (3, 4)), rng.uniform(0, 6.3, 3)])
    points = rng.uniform(0, 512, (3, 16, 2))
    np.testing.assert_allclose(from_block_frame(states, to_block_frame(states, points)), points)


def test_make_samples_history_and_chunk_padding():
    states = np.arange(4 * 5, dtype=float).reshape(4, 5)
    actions = np.arange(4 * 2, dtype=float).reshape(4, 2)
    cfg = TrainConfig(obs="state", n_obs=2, horizon=3, action_frame="absolute")
    obs, act = make_samples([(states, actions)], cfg)
    assert obs.shape == (4, 2, 5) and act.shape == (4, 3, 2)
    np.testing.assert_array_equal(obs[0], states[[0, 0]])  # first state repeated
    np.testing.assert_array_equal(obs[2], states[[1, 2]])  # oldest first
    np.testing.assert_array_equal(act[3], actions[[3, 3, 3]])  # last action repeated
    rel = make_samples(
        [(states, actions)], TrainConfig(obs="state", horizon=3, action_frame="relative")
    )[1]
    np.testing.assert_allclose(rel[1], actions[[1, 2, 3]] - states[1, :2])


def test_cache_key_depends_on_config_data_and_seed():
    base = training.cache_key(TrainConfig(), "abc", 0)
    assert base == training.cache_key(TrainConfig(), "abc", 0)
    assert (
        len(
            {
                base,
                training.cache_key(TrainConfig(steps=7), "abc", 0),
                training.cache_key(TrainConfig(), "abd", 0),
                training.cache_key(TrainConfig(), "abc", 1),
            }
        )
        == 4
    )


def test_a_stored_config_that_predates_a_field_gets_the_value_it_was_trained_with():
    """A checkpoint written before ``precision`` (or ``ema_warmup``) existed was trained in
    float32 without EMA warm-up, whatever today's defaults say; its key stays the same."""
    stored = asdict(TrainConfig(precision="fp32", ema_warmup=False, arch="mlp"))
    for name in [n for n in stored if n not in FIRST_FIELDS]:
        del stored[name]
    config = TrainConfig.from_dict(stored)
    assert config.precision == "fp32" and config.ema_warmup is False and config.arch == "mlp"
    assert training.cache_key(config, "abc", 0) == training.cache_key(
        TrainConfig.from_dict(stored | {"precision": "fp32"}), "abc", 0
    )
    assert TrainConfig.from_dict(stored | {"precision": "bf16"}).precision == "bf16"


def test_every_shipped_checkpoint_resolves_to_its_file_name():
    """The cache key of each shipped checkpoint's stored config, data and seed is the key in
    its file name: a change to the key's derivation (or to a field's default) that would
    orphan a shipped checkpoint fails here."""
    paths = sorted(training.SHIPPED_DIR.glob("*.pt"))
    assert paths
    for path in paths:
        state = training.read_state(path)
        config = TrainConfig.from_dict(state["config"])
        key = training.cache_key(config, state["dataset_sha256"], state["seed"])
        assert training.checkpoint_name(config, key) == path.name


def test_a_new_field_at_its_default_leaves_every_cache_key_as_it_was():
    """Adding an option is one field: with its default it changes no key (the rule of
    ``FIRST_FIELDS``), set otherwise it does."""
    wider = make_dataclass(
        "WiderConfig", [("momentum", float, field(default=0.0))], bases=(TrainConfig,),
        frozen=True,
    )  # fmt: skip
    for config in (TrainConfig(), TrainConfig(objective="flow", arch="mlp", steps=7)):
        values = asdict(config)
        before = training.cache_key(config, "abc", 3)
        assert training.cache_key(wider(**values), "abc", 3) == before
        assert training.cache_key(wider(**values, momentum=0.9), "abc", 3) != before
    assert training.cache_key(TrainConfig(device="meta"), "abc", 3) == training.cache_key(
        TrainConfig(), "abc", 3
    )  # where it trains is not what it is


def test_tiny_train_and_eval_end_to_end(tiny_demos, tmp_path):
    path = tiny_demos
    torch.set_num_threads(1)
    config = TrainConfig(objective="mip", hidden=32, depth=1, steps=30, batch_size=64)
    policy, meta = training.train(config, path, seed=0, progress=False)
    assert len(meta["loss_history"]) > 0 and np.isfinite(meta["loss_history"]).all()
    assert meta["loss_history"][-1] < meta["loss_history"][0]  # 30 Adam steps do reduce it
    # The same request loads the cached checkpoint instead of training again.
    again, meta2 = training.train(config, path, seed=0, progress=False)
    assert meta2["path"] == meta["path"]
    for a, b in zip(policy.net.parameters(), again.net.parameters(), strict=True):
        torch.testing.assert_close(a, b)
    # A corrupt cached checkpoint (an interrupted copy, a foreign file) is reported and
    # retrained, not crashed on; the retrained one replaces it (same seed: same weights).
    Path(meta["path"]).write_bytes(b"not a checkpoint")
    with pytest.warns(UserWarning, match="unreadable checkpoint"):
        fixed, meta3 = training.train(config, path, seed=0, progress=False)
    assert meta3["path"] == meta["path"] and training.load_checkpoint(meta3["path"])
    for a, b in zip(policy.net.parameters(), fixed.net.parameters(), strict=True):
        torch.testing.assert_close(a, b)
    # A file that is not a dataset: one line naming it and what was expected.
    text = tmp_path / "notes.txt"
    text.write_text("hello")
    with pytest.raises(ValueError, match=r"notes.txt: not a minipusht dataset \(expected an .npz"):
        data.load(text)
    result = evaluation.evaluate(
        policy, episodes=3, seed=0, progress=False, record=1, record_every=50
    )
    assert 0.0 <= result["success"] <= 1.0 and 0.0 <= result["score"] <= 1.0
    assert result["steps"].max() <= 300 and len(result["frames"]) == 1
    # Evaluation is reproducible: same policy, same seed, same episodes.
    repeat = evaluation.evaluate(again, episodes=3, seed=0, progress=False)
    np.testing.assert_array_equal(repeat["max_reward"], result["max_reward"])
    # Open-loop error per chunk index: with every step drawn (samples >= N), index k is the
    # mean distance between the k-th predicted and demonstrated actions over all steps.
    err = evaluation.open_loop_error(policy, path, samples=10_000)
    assert err.shape == (config.horizon,)
    dist = []
    for states, actions in data.load(path).episodes():
        past, future = chunk_indices(len(actions), config.n_obs, config.horizon)
        pred = policy.predict(states[past])  # MIP: deterministic, no generator needed
        dist.append(np.linalg.norm(pred - actions[future], axis=-1))
    np.testing.assert_allclose(err, np.concatenate(dist).mean(axis=0), rtol=1e-9)


def test_predict_shapes_for_a_generative_objective():
    config = TrainConfig(objective="flow", hidden=16, depth=1, obs="keypoints")
    net = ChunkPolicy.build_net(config)
    from minipusht.policies.chunk import Normaliser

    policy = ChunkPolicy(
        config,
        net,
        Normaliser(np.zeros(18), np.full(18, 512.0)),
        Normaliser(np.zeros(2), np.full(2, 512.0)),
    )
    states = np.tile(np.array([100.0, 100.0, 256.0, 256.0, 0.5]), (5, 2, 1))
    chunk = policy.predict(states, nfe=3, generator=torch.Generator().manual_seed(0))
    assert chunk.shape == (5, 16, 2)
    with pytest.raises(ValueError):
        policy.predict(states, nfe=0)


def test_shipped_checkpoints_load_and_act():
    paths = sorted(training.SHIPPED_DIR.glob("*.pt"))
    states = np.tile(np.array([100.0, 100.0, 256.0, 300.0, 0.5]), (2, 2, 1))
    objectives = set()
    for path in paths:
        policy, meta = training.load_checkpoint(path)
        assert meta["key"] in path.name
        # Stored as float16: 2 bytes a parameter, plus ~50 kB of metadata (loss history, curve).
        assert path.stat().st_size <= 2 * policy.n_parameters() + 100_000, path.name
        objectives.add(policy.config.objective)
        chunk = policy.predict(states, generator=torch.Generator().manual_seed(0))
        assert chunk.shape == (2, policy.config.horizon, 2) and np.isfinite(chunk).all()
    # The P1 table's seed-0 policies, which notebook 06 loads instead of training.
    assert {"regression", "flow", "mip", "straight_flow", "residual_regression"} <= objectives
    from minipusht.studies.p1 import OBJECTIVES

    for objective in OBJECTIVES:
        found = training.find_checkpoint(
            TrainConfig(objective=objective), data.load(training.DEFAULT_DATA).sha256, 0
        )
        assert found is not None and found.parent == training.SHIPPED_DIR, objective


@pytest.mark.parametrize(
    "argv, message",
    [
        (["train", "--data", "nope"], "no dataset 'nope'"),
        (["eval", "--checkpoint", "nope.pt"], "no checkpoint file"),
        (["train", "--objective", "mip", "--variant", "x"], "mip has no variant 'x'"),
        (["train", "--objective", "nope"], "unknown objective 'nope'; valid: regression, flow"),
        (["collect", "--style", "lazy"], "invalid choice"),
        (
            ["train", "--device", "tpu", "--steps", "1"],
            "device 'tpu' is not available here; valid: cpu",
        ),
    ],
)
def test_cli_bad_arguments_exit_2_with_one_line(argv, message, capsys):
    from minipusht.__main__ import main

    with pytest.raises(SystemExit) as exc:
        main(argv)
    assert exc.value.code == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert message in err[-1], err


def test_the_training_device_is_a_config_field_checked_before_training(tmp_path):
    """``TrainConfig.device`` says where a policy trains (no environment variable): one this
    machine lacks is refused before any work, naming the ones it has."""
    assert training.training_device("cpu").type == "cpu"
    config = TrainConfig(objective="regression", hidden=8, depth=1, steps=2, device="tpu")
    with pytest.raises(ValueError, match="device 'tpu' is not available here; valid: cpu"):
        training.train(config, "deterministic_s0_n1000", progress=False, cache_dir=tmp_path)
