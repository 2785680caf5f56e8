"""The coursework checks of notebooks 06 and 07 accept the reference answers and reject
typical wrong ones with a hint; the Push-T lab's budget and hidden states."""

import dataclasses

import numpy as np
import pytest

from minipusht import data
from minipusht.policies.chunk import TrainConfig, make_samples
from tutorial.checks import QUICK_ENV
from tutorial.checks import minipusht as checks

# --- reference answers, written from scratch as in tutorial/solutions/ -----------------------


def chunk_samples(states, actions, n_obs, horizon):
    steps = len(actions)
    t = np.arange(steps)
    past = np.clip(t[:, None] + np.arange(1 - n_obs, 1)[None, :], 0, steps - 1)
    future = np.clip(t[:, None] + np.arange(horizon)[None, :], 0, steps - 1)
    return states[past], actions[future]


def test_chunk_samples_check():
    checks.check_chunk_samples(chunk_samples)

    def newest_first(states, actions, n_obs, horizon):
        obs, act = chunk_samples(states, actions, n_obs, horizon)
        return obs[:, ::-1], act

    with pytest.raises(AssertionError, match="oldest first"):
        checks.check_chunk_samples(newest_first)

    def delegated(states, actions, n_obs, horizon):
        config = TrainConfig(obs="state", n_obs=n_obs, horizon=horizon, action_frame="absolute")
        return make_samples([(states, actions)], config)

    with pytest.raises(AssertionError, match="uses the library"):
        checks.check_chunk_samples(delegated)


def _reference_rollout(policy, env, reset_seed, n_action, clip=True):
    state, _ = env.reset(seed=reset_seed)
    history = np.repeat(state[None], policy.config.n_obs, axis=0)
    steps = 0
    while True:
        chunk = policy.predict(history[None])[0]
        if clip:
            chunk = np.clip(chunk, 0.0, 512.0)
        for action in chunk[:n_action]:
            state, _, terminated, truncated, _ = env.step(action)
            steps += 1
            history = np.concatenate([history[1:], state[None]])
            if terminated or truncated:
                return bool(terminated), steps


def test_rollout_check_accepts_the_reference_and_rejects_unclipped_or_delegated_rollouts():
    """The shipped seed-0 regression policy, three episodes each way (~10 s)."""
    from minipusht import load_policy
    from minipusht.policies.evaluation import evaluate

    policy = load_policy("regression")
    checks.check_rollout(_reference_rollout, policy)

    def unclipped(policy, env, reset_seed, n_action):
        return _reference_rollout(policy, env, reset_seed, n_action, clip=False)

    with pytest.raises(AssertionError, match="clip every executed action"):
        checks.check_rollout(unclipped, policy)

    def delegated(policy, env, reset_seed, n_action):
        r = evaluate(policy, 1, n_action=n_action, reset_seeds=[reset_seed], progress=False)
        return bool(r["successes"][0]), int(r["steps"][0])

    with pytest.raises(AssertionError, match="evaluate is minipusht.policies.evaluation.evaluate"):
        checks.check_rollout(delegated, policy)

    def replayed(policy, env, reset_seed, n_action):  # the library's episode, replayed on env
        import minipusht

        r = minipusht.evaluate(policy, 1, n_action=n_action, reset_seeds=[reset_seed],
                               progress=False, trajectories=True)  # fmt: skip
        env.reset(seed=reset_seed)
        for action in r["actions"][0]:
            env.step(action)
        return bool(r["successes"][0]), len(r["actions"][0])

    with pytest.raises(AssertionError, match="calls the library .*evaluate.* at run time"):
        checks.check_rollout(replayed, policy)

    def replan_every_step(policy, env, reset_seed, n_action):
        return _reference_rollout(policy, env, reset_seed, 1)

    with pytest.raises(AssertionError, match="reset seed 11"):
        checks.check_rollout(replan_every_step, policy)


# --- the Push-T lab (its rows in test_tutorial_graders: the tiny budget) ---------------------


def test_the_lab_budget_is_the_full_one_unless_quick(monkeypatch):
    monkeypatch.delenv(QUICK_ENV, raising=False)
    assert checks.lab_budget() == checks.FULL_LAB and checks.FULL_LAB.graded
    monkeypatch.setenv(QUICK_ENV, "1")
    assert checks.lab_budget() == checks.QUICK_LAB and not checks.QUICK_LAB.graded


@pytest.mark.slow
def test_the_lab_runs_the_hidden_states_and_grades_the_score_only_on_a_graded_budget(capsys):
    """The tiny budget twice (~1 min): ungraded, the student's rollout is handed exercise 2's
    three reset seeds, then the grading stream's, and the score is said not to be graded;
    graded, the same barely trained policy fails on its score."""
    from test_tutorial_checks_core import mip_loss, mip_sample

    seen = []

    def spying(policy, env, reset_seed, n_action):
        seen.append(reset_seed)
        return _reference_rollout(policy, env, reset_seed, n_action)

    checks.check_pusht_lab(mip_loss, mip_sample, spying, checks.QUICK_LAB)
    assert seen[3:] == data.grading_reset_seeds(0, checks.QUICK_LAB.episodes)
    assert "score not graded: the tiny budget" in capsys.readouterr().out
    graded = dataclasses.replace(checks.QUICK_LAB, graded=True)
    with pytest.raises(AssertionError, match="below 0.8"):
        checks.check_pusht_lab(mip_loss, mip_sample, _reference_rollout, graded)
