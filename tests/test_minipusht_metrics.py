"""The closed-loop metrics and the scaling every Push-T policy sees.

``evaluate`` is driven by a scripted pusher (no network) whose episodes' reward rises, peaks
and falls, so the mean max reward (the score) and the mean final reward differ; the expected
numbers are recomputed from the recorded trajectory with ``coverage_of_pose``.
"""

import math

import numpy as np
import pytest

from minipusht.env import GOAL_POSE, coverage_of_pose
from minipusht.policies import evaluation
from minipusht.policies.chunk import Normaliser

GX, GY, GA = GOAL_POSE
# The T's symmetry axis is the block frame's v axis; pushing the stem's end along -v goes
# through the centre of gravity (no torque), so the block slides without turning.
PUSH = np.array([math.sin(GA), -math.cos(GA)])  # R(angle) (0, -1) at the goal angle
ACROSS = np.array([math.cos(GA), math.sin(GA)])  # R(angle) (1, 0)


def start_state(behind: float, across: float) -> np.ndarray:
    """The block at the goal angle, ``behind`` px short of the goal along the push and
    ``across`` px to its side (coverage at best 1 - 120 across / 6300, the T's area); the
    agent 3 px behind the stem's end (block-frame (0, 120 + 15 + 3))."""
    origin = np.array([GX, GY]) - behind * PUSH + across * ACROSS
    agent = origin - 138 * PUSH
    return np.array([*agent, *origin, GA])


class ScriptedPusher:
    """Not a network: every chunk moves the PD target 12 px per step along ``PUSH`` from the
    agent's latest position, so the block is pushed onto the goal's line and past it."""

    n_obs, horizon, name = 2, 16, "scripted pusher"  # the policies.Policy protocol

    def predict(self, history, *, nfe=None, noise=None, generator=None):
        agent = np.asarray(history)[:, -1, :2]
        steps = 12.0 * np.arange(1, self.horizon + 1)
        return agent[:, None, :] + steps[None, :, None] * PUSH


def test_score_is_the_mean_of_each_episodes_best_reward():
    # Two pushes 8 and 4 px off the goal's line (peak coverage ~0.85 and ~0.92, no success),
    # and one start on the goal itself (coverage 1 > 0.95: success at the first step).
    starts = np.array([start_state(40, 8), start_state(40, 4), start_state(0, 0)])
    r = evaluation.evaluate(
        ScriptedPusher(), 3, start_states=starts, max_steps=24, trajectories=True, progress=False
    )
    assert r["steps"].tolist() == [24, 24, 1]
    rewards = [
        np.clip(np.array([coverage_of_pose(*s[2:]) for s in states[1:]]) / 0.95, 0, 1)
        for states in r["states"]
    ]
    for reward in rewards[:2]:  # the script does what it says: rise, peak, fall
        peak = int(np.argmax(reward))
        assert 0 < peak < len(reward) - 1 and reward[-1] < reward[peak] - 0.3
    best, final = np.array([x.max() for x in rewards]), np.array([x[-1] for x in rewards])
    # Coverage recomputed from the observed float64 pose (angle mod 2 pi): rounding only.
    np.testing.assert_allclose(r["max_reward"], best, atol=1e-9)
    np.testing.assert_allclose(r["final_reward"], final, atol=1e-9)
    assert r["score"] == pytest.approx(best.mean(), abs=1e-9)
    assert abs(r["score"] - final.mean()) > 0.2
    # Success: coverage over the threshold, which ends the episode; the score's clip at 1.
    assert best[2] == 1.0
    assert r["successes"].tolist() == [False, False, True] and r["success"] == 1 / 3


def test_normaliser_maps_the_fitted_range_onto_minus_one_one():
    rng = np.random.default_rng(0)
    x = rng.uniform(-3, 5, size=(50, 4, 3)) * [1.0, 100.0, 0.0] + [0.0, 0.0, 7.0]  # dim 2: 7
    norm = Normaliser.fit(x)
    np.testing.assert_array_equal(norm.low, x.reshape(-1, 3).min(0))  # over every leading axis
    np.testing.assert_array_equal(norm.high, x.reshape(-1, 3).max(0))
    y = norm.encode(x).reshape(-1, 3)
    # Exact affine maps in float64: equal to the ideal values up to rounding (1e-12).
    np.testing.assert_allclose(y[:, :2].min(0), -1, atol=1e-12)
    np.testing.assert_allclose(y[:, :2].max(0), 1, atol=1e-12)
    # Hand-computed: (x - (low + high) / 2) / ((high - low) / 2), for one entry.
    lo, hi = norm.low[1], norm.high[1]
    assert norm.encode(x)[3, 2, 1] == pytest.approx((x[3, 2, 1] - (lo + hi) / 2) / ((hi - lo) / 2))
    np.testing.assert_allclose(norm.decode(np.array([-1.0, 1.0, 0.0])), [norm.low[0], hi, 7.0])
    np.testing.assert_allclose(norm.decode(np.array([1.0, -1.0, 0.0])), [norm.high[0], lo, 7.0])


def test_normaliser_constant_dimensions_and_round_trip():
    x = np.array([[1.0, 7.0], [5.0, 7.0], [2.0, 7.0]])  # dim 0: centre 3, half-span 2
    norm = Normaliser.fit(x)
    # A constant dimension is centred but not scaled (no division by a zero span).
    np.testing.assert_allclose(norm.encode(x)[:, 1], 0.0)
    np.testing.assert_allclose(norm.encode(np.array([[4.0, 7.5]])), [[0.5, 0.5]])
    rng = np.random.default_rng(1)
    for values in (x, rng.normal(size=(5, 2)) * 10):  # fitted data and points outside its range
        # float64 rounding of one multiply-add each way
        np.testing.assert_allclose(norm.decode(norm.encode(values)), values, atol=1e-12)
        np.testing.assert_allclose(norm.encode(norm.decode(values)), values, atol=1e-12)
