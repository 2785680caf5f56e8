"""The Push-T environment: physics constants, resets, coverage, gymnasium API."""

import math
import warnings

import gymnasium as gym
import numpy as np
import pymunk
import pytest
from gymnasium.utils.env_checker import check_env

from minipusht import ENV_ID, PushTEnv
from minipusht import env as E


def test_physics_constants():
    env = PushTEnv()
    space = env.space
    assert tuple(space.gravity) == (0.0, 0.0)
    assert space.damping == 0.0
    walls = [s for s in space.shapes if isinstance(s, pymunk.Segment)]
    assert [(tuple(w.a), tuple(w.b)) for w in walls] == [
        ((5, 506), (5, 5)),
        ((5, 5), (506, 5)),
        ((506, 5), (506, 506)),
        ((5, 506), (506, 506)),
    ]
    assert all(w.radius == 2 for w in walls)
    assert env.agent.body_type == pymunk.Body.KINEMATIC
    (circle,) = env.agent.shapes
    assert circle.radius == 15
    assert env.block.mass == 1
    bar = [(-60, 30), (60, 30), (60, 0), (-60, 0)]
    assert env.block.moment == pytest.approx(2 * pymunk.moment_for_poly(1, bar), rel=1e-12)
    assert tuple(env.block.center_of_gravity) == (0.0, 45.0)
    boxes = sorted(sorted(tuple(v) for v in s.get_vertices()) for s in env.block.shapes)
    assert boxes == sorted(
        [
            sorted([(-60, 30), (60, 30), (60, 0), (-60, 0)]),
            sorted([(-15, 30), (-15, 120), (15, 120), (15, 30)]),
        ]
    )
    # The reference sets friction on the bodies, which pymunk ignores: shapes keep friction 0.
    assert all(s.friction == 0.0 for s in space.shapes)
    assert (E.K_P, E.K_V, E.DT, E.SUBSTEPS) == (100.0, 20.0, 0.01, 10)
    assert E.GOAL_AREA == 6300


def test_step_matches_reference_controller():
    """Each substep is acc = 100 (target - pos) + 20 (0 - vel); vel += acc dt; space.step(dt).

    Replayed here with pymunk's Vec2d arithmetic on a second copy of the same initial state: the
    two trajectories must agree bit for bit, including contacts with the block.
    """
    state = [240.0, 260.0, 256.0, 300.0, 0.3]
    actions = np.random.default_rng(0).uniform(150, 350, size=(40, 2))
    env = PushTEnv()
    env.reset(options={"reset_to_state": state})
    ref = PushTEnv()
    ref.reset(options={"reset_to_state": state})
    for action in actions:
        env.step(action)
        for _ in range(10):
            acc = 100 * (pymunk.Vec2d(*action) - ref.agent.position) + 20 * (
                pymunk.Vec2d(0, 0) - ref.agent.velocity
            )
            ref.agent.velocity += acc * 0.01
            ref.space.step(0.01)
        assert tuple(env.block.position) == tuple(ref.block.position)
        assert env.block.angle == ref.block.angle
        assert tuple(env.agent.position) == tuple(ref.agent.position)
    assert np.hypot(*(np.array(env.block.position) - (256.0, 300.0))) > 1.0  # it was pushed


def test_reset_to_state_semantics_and_round_trip():
    env = PushTEnv()
    ax, ay, bx, by, theta = 60.0, 70.0, 200.0, 220.0, 1.0
    obs, info = env.reset(options={"reset_to_state": [ax, ay, bx, by, theta]})
    # Position then angle: the block turns about its centre of gravity (0, 45).
    c, s = math.cos(theta), math.sin(theta)
    expected = (bx + 0 - (c * 0 - s * 45), by + 45 - (s * 0 + c * 45))
    np.testing.assert_allclose(obs[:2], [ax, ay], atol=1e-9)
    np.testing.assert_allclose(obs[2:4], expected, atol=1e-9)
    assert obs[4] == pytest.approx(theta)
    # reset_state() gives back a state that reproduces this pose.
    again, _ = env.reset(options={"reset_to_state": env.unwrapped.reset_state()})
    np.testing.assert_allclose(again, obs, atol=1e-9)


def test_reset_seed_reproducible_and_in_range():
    env = gym.make(ENV_ID)
    first = [env.reset(seed=s)[0] for s in range(20)]
    second = [env.reset(seed=s)[0] for s in range(20)]
    np.testing.assert_array_equal(np.array(first), np.array(second))
    assert len({tuple(o) for o in first}) == 20
    agent = np.array(first)[:, :2]
    assert agent.min() >= 50 and agent.max() <= 450  # the kinematic agent is not moved


def test_coverage_goal_far_and_against_a_pixel_count():
    gx, gy, ga = E.GOAL_POSE
    assert E.coverage_of_pose(gx, gy, ga) == pytest.approx(1.0, abs=1e-12)
    assert E.coverage_of_pose(gx, gy, ga + 2 * math.pi) == pytest.approx(1.0, abs=1e-12)
    assert E.coverage_of_pose(450.0, 80.0, 0.0) == 0.0
    # Independent estimate: count 0.25-pixel grid points inside both Ts. The grid error is
    # about perimeter * spacing / area ~ 1e-3; 5e-3 leaves room for it.
    rng = np.random.default_rng(1)
    xs = np.arange(100, 420, 0.25) + 0.125
    px, py = np.meshgrid(xs, xs)

    def inside(pose):
        mask = np.zeros(px.shape, dtype=bool)
        for poly in E.t_polygons(*pose):
            inner = np.ones(px.shape, dtype=bool)
            for i in range(4):
                (x0, y0), (x1, y1) = poly[i], poly[(i + 1) % 4]
                inner &= (x1 - x0) * (py - y0) - (y1 - y0) * (px - x0) <= 0
            mask |= inner
        return mask

    goal = inside(E.GOAL_POSE)
    for _ in range(4):
        pose = (gx + rng.uniform(-30, 30), gy + rng.uniform(-30, 30), ga + rng.uniform(-0.6, 0.6))
        estimate = (inside(pose) & goal).sum() / goal.sum()
        assert E.coverage_of_pose(*pose) == pytest.approx(estimate, abs=5e-3)


def test_check_env_passes_with_only_the_normalisation_hint():
    env = gym.make(ENV_ID)
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        check_env(env.unwrapped)
    messages = [str(w.message) for w in caught]
    # The action is a pixel target in [0, 512]^2 as in the reference, so gymnasium's advice to
    # normalise the action box is expected; any other warning is a failure.
    assert all("symmetric and normalized" in m for m in messages), messages


def test_vector_env():
    envs = gym.make_vec(ENV_ID, num_envs=3, vectorization_mode="sync")
    obs, info = envs.reset(seed=0)
    assert obs.shape == (3, 5)
    obs2, reward, terminated, truncated, info = envs.step(np.full((3, 2), 256.0))
    assert obs2.shape == (3, 5) and reward.shape == (3,) and "coverage" in info
    assert np.all((reward >= 0) & (reward <= 1))
    envs.close()


@pytest.mark.parametrize("bad", [np.nan, np.inf, -np.inf])
def test_non_finite_action_raises(bad):
    env = PushTEnv()
    env.reset(seed=0)
    with pytest.raises(ValueError):
        env.step(np.array([bad, 100.0]))


def test_observation_types_and_render():
    env = PushTEnv(obs_type="keypoints", render_size=128)
    obs, info = env.reset(seed=3)
    assert obs.shape == (18,) and env.observation_space.contains(obs)
    assert set(info) >= {"coverage", "is_success"}
    corners = obs[:16].reshape(8, 2)
    np.testing.assert_allclose(np.linalg.norm(corners[0] - corners[1]), 120.0, atol=1e-9)
    frame = env.render()
    assert frame.shape == (128, 128, 3) and frame.dtype == np.uint8
    assert (frame == E.COLORS["goal"]).all(-1).any() and (frame == E.COLORS["agent"]).all(-1).any()
    pixels = PushTEnv(obs_type="pixels")
    image, _ = pixels.reset(seed=3)
    assert image.shape == (96, 96, 3) and pixels.observation_space.contains(image)


def test_time_limit_and_success_termination():
    env = gym.make(ENV_ID)
    gx, gy, ga = E.GOAL_POSE
    env.reset(options={"reset_to_state": [40.0, 40.0, gx, gy, ga]})
    env.unwrapped.block.position = (gx, gy)  # put the block origin exactly on the goal's
    _, reward, terminated, truncated, info = env.step(np.array([40.0, 40.0]))
    assert terminated and info["is_success"] and reward == 1.0 and not truncated
    env.reset(seed=0)
    steps, truncated = 0, False
    while not truncated:
        _, _, terminated, truncated, _ = env.step(np.array([40.0, 40.0]))
        steps += 1
        assert not terminated
    assert steps == 300
