"""Checks for the coursework of ``tutorial/06_minipusht.ipynb``."""

import gymnasium as gym
import numpy as np

from minipusht import ENV_ID
from minipusht.policy import TrainConfig, make_samples
from minipusht.train_eval import evaluate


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
        got = student_chunk_samples(states, actions, n_obs, horizon)
        assert isinstance(got, tuple) and len(got) == 2, "return the pair (obs, act)"
        obs, act = (np.asarray(x) for x in got)
        config = TrainConfig(obs="state", n_obs=n_obs, horizon=horizon)
        want_obs, want_act = make_samples([(states, actions)], config)
        assert obs.shape == want_obs.shape, f"obs shape {obs.shape} != {want_obs.shape}"
        assert act.shape == want_act.shape, f"act shape {act.shape} != {want_act.shape}"
        if not np.allclose(obs, want_obs):
            if np.allclose(obs, want_obs[:, ::-1]):
                raise AssertionError("history order: oldest first, the current state last")
            raise AssertionError("obs: pad the start by repeating the first state")
        assert np.allclose(act, want_act), "act: actions t .. t + horizon - 1, last one repeated"


def check_rollout(student_rollout, policy) -> None:
    """``student_rollout(policy, env, reset_seed, n_action)`` -> ``(success, steps)`` for one
    closed-loop episode: re-plan every ``n_action`` steps from the last ``n_obs`` states, execute
    the first ``n_action`` actions of the chunk (clipped to [0, 512]), stop when the episode ends.
    Compared with ``minipusht.train_eval.evaluate`` on the same initial states (``policy`` must be
    deterministic: regression or MIP)."""
    env = gym.make(ENV_ID)
    for reset_seed, n_action in ((11, 8), (12, 4)):
        got = student_rollout(policy, env, reset_seed, n_action)
        assert isinstance(got, tuple) and len(got) == 2, "return (success, steps)"
        success, steps = bool(got[0]), int(got[1])
        want = evaluate(
            policy, 1, seed=0, n_action=n_action, reset_seeds=[reset_seed], progress=False
        )
        want_steps = int(want["steps"][0])
        assert steps <= 300, "the episode is truncated at 300 steps"
        assert steps == want_steps, (
            f"reset seed {reset_seed}, n_action {n_action}: {steps} steps, the library took "
            f"{want_steps}; check the history update (append the newest state, drop the oldest) "
            "and that you re-plan after n_action steps"
        )
        assert success == bool(want["successes"][0]), "success = terminated (coverage > 0.95)"
    env.close()
