"""Checks for the coursework of ``tutorial/06_minipusht.ipynb``."""

import gymnasium as gym
import numpy as np

from minipusht import ENV_ID
from minipusht.policies.chunk import TrainConfig, make_samples
from minipusht.policies.evaluation import BLOCK, evaluate

from .guard import Against, call_without

#: what each check grades against (the answer may not reach it: ``guard.call_without``)
MAKE_SAMPLES = Against(
    "minipusht.policies.chunk.make_samples", "minipusht.policies.chunk.chunk_indices"
)
OFF_MANIFOLD = Against("minipusht.policies.probe.off_manifold_norm")
FINITE_DIFFERENCE = Against("minipusht.studies.lipschitz.finite_difference_constant")
ROLLOUT = Against("minipusht.policies.evaluation.evaluate")  # also minipusht.evaluate


def _toy_episode(seed: int, steps: int):
    rng = np.random.default_rng(seed)
    states = rng.uniform(0, 512, (steps, 5))
    actions = rng.uniform(0, 512, (steps, 2))
    return states, actions


def check_chunk_samples(student_chunk_samples) -> None:
    """``student_chunk_samples(states (T, 5), actions (T, 2), n_obs, horizon)`` ->
    ``(obs (T, n_obs, 5), act (T, horizon, 2))``: the state history ending at each step (oldest
    first, the first state repeated before the start) and the next ``horizon`` actions (the last
    action repeated past the end)."""
    for seed, steps, n_obs, horizon in ((0, 5, 2, 3), (1, 12, 3, 16), (2, 1, 2, 4)):
        states, actions = _toy_episode(seed, steps)
        got = call_without(student_chunk_samples, MAKE_SAMPLES, states, actions, n_obs, horizon,
                           what="chunk_samples")  # fmt: skip
        assert isinstance(got, tuple) and len(got) == 2, "return the pair (obs, act)"
        obs, act = (np.asarray(x) for x in got)
        config = TrainConfig(obs="state", n_obs=n_obs, horizon=horizon, action_frame="absolute")
        want_obs, want_act = make_samples([(states, actions)], config)
        assert obs.shape == want_obs.shape, f"obs shape {obs.shape} != {want_obs.shape}"
        assert act.shape == want_act.shape, f"act shape {act.shape} != {want_act.shape}"
        if not np.allclose(obs, want_obs):
            if np.allclose(obs, want_obs[:, ::-1]):
                raise AssertionError("history order: oldest first, the current state last")
            raise AssertionError("obs: pad the start by repeating the first state")
        assert np.allclose(act, want_act), "act: actions t .. t + horizon - 1, last one repeated"


class _Recorder(gym.Wrapper):
    """The env a student's rollout is given: it records every action executed."""

    def __init__(self, env):
        super().__init__(env)
        self.actions = []

    def step(self, action):
        self.actions.append(np.array(action, dtype=float))
        return self.env.step(action)


class _Overshoot:
    """``policy`` with every planned action pushed 3x as far from the table's centre, so that
    many leave [0, 512]: a rollout that does not clip then executes other actions."""

    def __init__(self, policy):
        self._policy = policy

    def __getattr__(self, name):
        return getattr(self._policy, name)

    def predict(self, *args, **kwargs):
        return 256.0 + 3.0 * (self._policy.predict(*args, **kwargs) - 256.0)


class _Planned:
    """``policy`` with the network called on ``BLOCK`` rows, the history's padded with copies
    of its last row, as ``evaluate`` calls it (``evaluation.plan``, which the answer may not
    reach: a row's float rounding can differ between a batch of one and a block), so that a
    correct rollout executes exactly the library's actions (``policy`` is deterministic)."""

    def __init__(self, policy):
        self._policy = policy

    def __getattr__(self, name):
        return getattr(self._policy, name)

    def predict(self, history, *, nfe=None, noise=None, generator=None):
        history = np.asarray(history)
        pad = max(BLOCK - len(history), 0)
        block = np.concatenate([history, np.repeat(history[-1:], pad, axis=0)])
        return self._policy.predict(block, nfe=nfe, noise=noise)[: len(history)]


def check_rollout(student_rollout, policy) -> None:
    """``student_rollout(policy, env, reset_seed, n_action)`` -> ``(success, steps)`` for one
    closed-loop episode: re-plan every ``n_action`` steps from the last ``n_obs`` states, execute
    the first ``n_action`` actions of the chunk (clipped to [0, 512]), stop when the episode ends.
    The actions it executes on ``env`` are compared one by one with those of
    ``minipusht.policies.evaluation.evaluate`` on the same initial state, also for a policy whose
    plans overshoot the table (``policy`` must be deterministic: regression or MIP)."""
    cases = ((policy, 11, 8), (policy, 12, 4), (_Overshoot(policy), 13, 8))
    for planner, reset_seed, n_action in cases:
        env = _Recorder(gym.make(ENV_ID))
        got = call_without(student_rollout, ROLLOUT, _Planned(planner), env, reset_seed,
                           n_action, what="rollout")  # fmt: skip
        env.close()
        assert isinstance(got, tuple) and len(got) == 2, "return (success, steps)"
        success, steps = bool(got[0]), int(got[1])
        assert env.actions, "step the env you are given (env.step), one action at a time"
        assert steps == len(env.actions), "steps = the number of env.step calls"
        assert steps <= 300, "the episode is truncated at 300 steps"
        executed = np.array(env.actions)
        assert ((executed >= 0) & (executed <= 512)).all(), (
            "clip every executed action to [0, 512]: the env does not, and a plan can leave the "
            "table"
        )
        want = evaluate(
            planner, 1, seed=0, n_action=n_action, reset_seeds=[reset_seed], progress=False,
            trajectories=True,
        )  # fmt: skip
        want_actions = np.asarray(want["actions"][0])
        assert steps == len(want_actions), (
            f"reset seed {reset_seed}, n_action {n_action}: {steps} steps, the library took "
            f"{len(want_actions)}; check the history update (append the newest state, drop the "
            "oldest) and that you re-plan after n_action steps"
        )
        assert np.allclose(executed, want_actions, atol=1e-4), (
            f"reset seed {reset_seed}, n_action {n_action}: the executed actions differ from the "
            "library's; plan from the last n_obs states (oldest first) and execute the chunk's "
            "first n_action actions in order"
        )
        assert success == bool(want["successes"][0]), "success = terminated (coverage > 0.95)"


def check_off_manifold_norm(student_off_manifold_norm) -> None:
    """``student_off_manifold_norm(pred (B, D), neighbours (B, k, D))`` -> ``(B,)``: the distance
    ``min_c ||pred - A c||`` of each prediction from the span of its ``k`` neighbour actions."""
    from minipusht.policies.probe import off_manifold_norm

    rng = np.random.default_rng(0)
    for b, k, d in ((4, 3, 8), (6, 1, 5), (3, 4, 32)):
        neighbours = rng.normal(size=(b, k, d))
        pred = rng.normal(size=(b, d))
        got = call_without(student_off_manifold_norm, OFF_MANIFOLD, pred, neighbours,
                           what="off_manifold_norm")  # fmt: skip
        got = np.asarray(got, dtype=float)
        assert got.shape == (b,), f"return one norm per prediction, shape ({b},), got {got.shape}"
        if np.allclose(got, np.linalg.norm(pred, axis=1)):
            raise AssertionError("subtract the projection onto the span, not nothing")
        inside = np.einsum("bk,bkd->bd", rng.normal(size=(b, k)), neighbours)
        in_span = call_without(student_off_manifold_norm, OFF_MANIFOLD, inside, neighbours,
                               what="off_manifold_norm")  # fmt: skip
        in_span = np.asarray(in_span, dtype=float)
        assert np.allclose(in_span, 0, atol=1e-6), "a combination of the neighbours has norm 0"
        want = off_manifold_norm(pred, neighbours)
        assert np.allclose(got, want, rtol=1e-6), (
            "least squares: c = argmin ||A c - pred|| with A (D, k) the neighbours as columns"
        )


def check_finite_difference_constant(student_constant) -> None:
    """``student_constant(a_nominal (S, A), a_pert (S, P, A), o_nominal (S, D), o_pert (S, P, D))``
    -> float: per state the largest ``||a_i - a|| / ||o_i - o||`` over perturbations, averaged
    over states."""
    from minipusht.studies.lipschitz import finite_difference_constant

    rng = np.random.default_rng(1)
    s, p, a, d = 5, 7, 2, 6
    args = (
        rng.normal(size=(s, a)),
        rng.normal(size=(s, p, a)),
        rng.normal(size=(s, d)),
        rng.normal(size=(s, p, d)),
    )
    want = finite_difference_constant(*args)
    got = float(call_without(student_constant, FINITE_DIFFERENCE, *args, what="the constant"))
    a_nom, a_pert, o_nom, o_pert = args
    ratio = np.linalg.norm(a_pert - a_nom[:, None], axis=-1) / np.linalg.norm(
        o_pert - o_nom[:, None], axis=-1
    )
    if np.isclose(got, ratio.mean()):
        raise AssertionError("take the max over perturbations per state, then the mean")
    if np.isclose(got, ratio.max()):
        raise AssertionError("the max is per state; then average the states' maxima")
    assert np.isclose(got, want), f"got {got:.4f}, expected {want:.4f}"
    # A linear policy a = M o has constant ||M (o_i - o)|| / ||o_i - o|| <= ||M||_op.
    m = rng.normal(size=(a, d))
    o_nom, o_pert = args[2], args[3]
    linear = (o_nom @ m.T, o_pert @ m.T, o_nom, o_pert)
    lin = float(call_without(student_constant, FINITE_DIFFERENCE, *linear, what="the constant"))
    assert lin <= np.linalg.norm(m, 2) + 1e-9, "a linear map's ratio cannot exceed its norm"
