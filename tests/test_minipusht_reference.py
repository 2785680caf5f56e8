"""The env replays gym-pusht's trajectories exactly (``tests/data/pusht_reference.npz``).

The reference file was recorded with gym-pusht 0.1.8 on pymunk 6.11.1 by
``tests/data/make_pusht_reference.py``: straight pushes, off-centre pushes that turn the T,
presses against each wall and into a corner, a start on the goal, and random walks. Replaying
the same open-loop actions through ``minipusht/PushT-v0`` must give the same states, coverages,
rewards and terminations. Chipmunk's contact solver is the part that drifts between pymunk
releases (pymunk 7.4.0 moves the block by up to 29 px in a single step on these episodes), which
is why ``requirements.txt`` pins the release that matches.
"""

from pathlib import Path

import gymnasium as gym
import numpy as np
import pytest

import minipusht  # noqa: F401  (registers minipusht/PushT-v0)
from toyexp.plumbing import files

REFERENCE = files.read_npz(  # one line naming the file and the fix if it is truncated
    Path(__file__).parent / "data" / "pusht_reference.npz",
    ("names", "reset_states", "actions", "states", "coverages", "rewards", "terminated"),
    fix="restore it with `git checkout -- tests/data/pusht_reference.npz` or re-record it with "
    "tests/data/make_pusht_reference.py",
)
NAMES = [str(n) for n in REFERENCE["names"]]


def replay(index: int) -> dict[str, np.ndarray]:
    env = gym.make("minipusht/PushT-v0", obs_type="state", render_mode=None)
    obs, info = env.reset(options={"reset_to_state": REFERENCE["reset_states"][index]})
    states, coverages, rewards, terminated = [obs], [info["coverage"]], [], []
    for action in REFERENCE["actions"][index]:
        obs, reward, term, _, info = env.step(action)
        states.append(obs)
        coverages.append(info["coverage"])
        rewards.append(reward)
        terminated.append(term)
    env.close()
    return {
        "states": np.array(states),
        "coverages": np.array(coverages),
        "rewards": np.array(rewards),
        "terminated": np.array(terminated),
    }


@pytest.mark.parametrize("index", range(len(NAMES)), ids=NAMES)
def test_replay_matches_gym_pusht(index):
    ours = replay(index)
    # The physics is the same Chipmunk arithmetic in float64 on both sides: states are equal bit
    # for bit. Angles are compared modulo 2 pi as both report `angle % (2 pi)`.
    np.testing.assert_array_equal(ours["states"], REFERENCE["states"][index])
    # Coverage: we clip the T's two convex boxes exactly, gym-pusht intersects shapely polygons;
    # the two area computations round differently, at ~1e-15 of the goal area.
    np.testing.assert_allclose(ours["coverages"], REFERENCE["coverages"][index], rtol=0, atol=1e-9)
    np.testing.assert_allclose(ours["rewards"], REFERENCE["rewards"][index], rtol=0, atol=1e-9)
    np.testing.assert_array_equal(ours["terminated"], REFERENCE["terminated"][index])


def test_reference_exercises_contact():
    """The file is only a test of contact physics if the block moves and the T reaches the goal."""
    block_path = np.abs(np.diff(REFERENCE["states"][:, :, 2:4], axis=1)).sum(axis=(1, 2))
    assert (block_path > 20).sum() >= len(NAMES) - 1, block_path
    assert REFERENCE["terminated"].any() and not REFERENCE["terminated"].all()
