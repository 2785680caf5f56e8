"""The scripted expert and the demonstration datasets."""

import gymnasium as gym
import numpy as np
import pytest

from minipusht import ENV_ID, data
from minipusht.expert import STYLES, Expert, run_episode


@pytest.mark.parametrize("style", STYLES)
def test_expert_succeeds_on_a_handful_of_seeds(style):
    # Measured over 100 evaluation states it succeeds on all of them (results/README.md); a
    # few fixed seeds per style must therefore all succeed well within the 300-step limit.
    env = gym.make(ENV_ID)
    expert = Expert(style, seed=1)
    for seed in data.validation_reset_seeds(7, 3):
        episode = run_episode(env, expert, seed=seed)
        assert episode["success"], (style, seed, episode["coverage"].max())
        assert episode["coverage"][-1] > 0.95


def test_multimodal_expert_varies_with_its_seed_and_deterministic_does_not():
    env = gym.make(ENV_ID)
    paths = {}
    for style in ("deterministic", "multimodal"):
        runs = [run_episode(env, Expert(style, seed=s), seed=11)["obs"][:40, :2] for s in range(4)]
        paths[style] = max(np.abs(r - runs[0]).max() for r in runs[1:])
    assert paths["deterministic"] == 0.0
    assert paths["multimodal"] > 20.0  # pixels: a different route, not rounding


def test_noisy_style_records_the_noise_free_action():
    env = gym.make(ENV_ID)
    episode = run_episode(env, Expert("noisy", seed=0), seed=5, max_steps=30)
    noise = episode["actions"] - episode["intended"]
    assert 1.0 < np.abs(noise).mean() < 10.0  # noise_std = 4 px (clipping at the box aside)
    clean = run_episode(env, Expert("deterministic", seed=0), seed=5, max_steps=30)
    np.testing.assert_array_equal(clean["actions"], clean["intended"])


def test_invalid_style():
    with pytest.raises(ValueError, match="deterministic"):
        Expert("clumsy")


def test_collect_is_reproducible_and_checksum_detects_tampering(tmp_path):
    first = data.collect("multimodal", 2, seed=5, progress=False)
    second = data.collect("multimodal", 2, seed=5, progress=False)
    for key in ("states", "actions", "intended", "coverage", "episode_ends", "reset_seeds"):
        np.testing.assert_array_equal(getattr(first, key), getattr(second, key))
    path = tmp_path / "demo.npz"
    digest = data.save(first, path)
    loaded = data.load(path)
    assert loaded.sha256 == digest and loaded.n_episodes == 2
    np.testing.assert_array_equal(loaded.actions, first.actions)
    assert np.all(loaded.coverage[loaded.episode_ends - 1] > 0.95)  # every episode succeeded
    # Rewrite the file with one action changed but the old checksum: load must refuse it.
    with np.load(path) as f:
        arrays = {k: f[k] for k in f.files}
    arrays["actions"] = arrays["actions"].copy()
    arrays["actions"][3, 0] += 1e-6
    np.savez_compressed(path, **arrays)
    with pytest.raises(ValueError, match="checksum"):
        data.load(path)


def test_shipped_datasets():
    files = sorted(data.DATA_DIR.glob("*.npz"))
    assert sum(f.stat().st_size for f in files) <= 20e6
    styles = set()
    for f in files:
        ds = data.load(f)  # verifies the checksum
        styles.add(ds.meta["style"])
        assert ds.states.shape == (len(ds.actions), 5)
        assert ds.episode_ends[-1] == len(ds.actions)
    assert {"deterministic", "multimodal"} <= styles
    for name in ("deterministic_s0_n1000", "multimodal_s0_n200"):
        assert data.load(name).n_episodes >= 200


def test_a_prefix_of_a_shipped_dataset_is_what_collect_writes(tmp_path):
    """``deterministic_s0_n200`` is derived from the shipped 1000 episodes, not shipped: the
    derivation must equal a fresh collection bit for bit (checksum included), or every cached
    policy trained on it would silently change key."""
    fresh = data.collect("deterministic", 3, 0, progress=False)
    derived = data.prefix(data.load("deterministic_s0_n1000"), 3)
    assert data.save(fresh, tmp_path / "fresh.npz") == derived.sha256
    assert derived.meta["attempts"] == fresh.meta["attempts"]
    assert data.load("deterministic_s0_n200").n_episodes == 200
    with pytest.raises(FileNotFoundError, match="shipped"):
        data.load("deterministic_s0_n5000")
