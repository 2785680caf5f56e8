"""Closed-loop evaluation: an episode's result does not depend on the episodes beside it, and
the evaluation states come in disjoint streams (validation for choices, test for reports)."""

import gymnasium as gym
import numpy as np
import pytest
import torch

from minipusht import ENV_ID, data
from minipusht.policies import evaluation
from minipusht.policies.chunk import ChunkPolicy, Normaliser, TrainConfig
from minipusht.studies import deterministic


def untrained(objective: str) -> ChunkPolicy:
    """A small randomly initialised policy (seeded): its actions depend on its noise, which is
    all these tests need (an untrained policy rarely moves the block, so they compare the
    executed actions too, not only the rewards)."""
    config = TrainConfig(objective=objective, hidden=16, depth=1, obs="keypoints")
    torch.manual_seed(0)
    net = ChunkPolicy.build_net(config)
    obs = Normaliser(np.zeros(18), np.full(18, 512.0))
    return ChunkPolicy(config, net, obs, Normaliser(np.zeros(2), np.full(2, 512.0)))


# A low success threshold ends some episodes at their first steps and not others, so that the
# set of active episodes shrinks while the others run (the batch composition changes).
EARLY_ENDS = {"success_threshold": 0.15}


@pytest.mark.parametrize(
    ("objective", "noise", "stream"),
    [("flow", None, None), ("mip", "gaussian", data.validation_reset_seeds)],
)
def test_an_episode_does_not_depend_on_how_many_episodes_share_its_batch(objective, noise, stream):
    policy = untrained(objective)
    kwargs = dict(noise=noise, max_steps=48, env_kwargs=EARLY_ENDS, trajectories=True,
                  progress=False)  # fmt: skip
    few = evaluation.evaluate(
        policy, 3, reset_seeds=None if stream is None else stream(0, 3), **kwargs
    )
    many = evaluation.evaluate(
        policy, 7, reset_seeds=None if stream is None else stream(0, 7), **kwargs
    )
    assert len(set(many["steps"].tolist())) > 1  # some episodes ended while others ran
    for key in ("max_reward", "steps", "successes", "final_reward"):
        np.testing.assert_array_equal(few[key], many[key][:3], err_msg=key)
    for a, b in zip(few["actions"], many["actions"][:3], strict=True):
        np.testing.assert_array_equal(a, b)  # exactly: the same noise, the same rounding


class Recording:
    """A policy that records the batch sizes it is called with (zeros as actions)."""

    n_obs, horizon, name = 2, 16, "recording"

    def __init__(self):
        self.rows = []

    def predict(self, history, *, nfe=None, noise=None, generator=None):
        self.rows.append(len(history))
        return np.zeros((len(history), self.horizon, 2))


def test_the_network_always_sees_blocks_of_the_same_size():
    """A CPU matrix product may round a row differently at another batch size, so every call
    gets ``BLOCK`` rows however many episodes are active."""
    policy = Recording()
    evaluation.evaluate(policy, evaluation.BLOCK + 2, max_steps=16, progress=False)
    assert set(policy.rows) == {evaluation.BLOCK}


def test_each_episode_draws_its_rows_from_its_own_generator():
    """One draw of ``K * m`` rows inside ``PerEpisodeDraws``: episode k's ``m`` rows are what
    its own generator gives (m = 1, and m = 4 as flow's mean action draws)."""
    placeholder = torch.Generator()
    for m in (1, 4):
        mine = evaluation.episode_generators(0, 3)
        with evaluation.PerEpisodeDraws(placeholder, mine):
            got = torch.randn((3 * m, 5, 2), generator=placeholder)
        want = [torch.randn((m, 5, 2), generator=g) for g in evaluation.episode_generators(0, 3)]
        torch.testing.assert_close(got, torch.cat(want), rtol=0, atol=0)


def test_evaluate_starts_from_the_test_states_by_default():
    episodes = 3
    r = evaluation.evaluate(Recording(), episodes, max_steps=1, trajectories=True, progress=False)
    env = gym.make(ENV_ID)
    for start, reset_seed in zip(r["states"], data.test_reset_seeds(0, episodes), strict=True):
        np.testing.assert_array_equal(start[0], env.reset(seed=reset_seed)[0])


def test_the_validation_and_test_streams_are_disjoint_from_each_other_and_the_rest():
    """For seeds 0-2 and 2000 episodes each, no reset seed is in two of: validation (the states
    the recipe was chosen on), test, the deterministic study's stream, the demonstrations'
    reset seeds (every shipped dataset and 4000 data-stream attempts per seed), the tutorial
    lab's hidden grading states."""
    seeds, n = range(3), 2000

    def of(stream: int, items: int = n) -> set[int]:
        return {data.stream_seed(stream, s, i) for s in seeds for i in range(items)}

    shipped = {int(x) for path in data.DATA_DIR.glob("*.npz") for x in data.load(path).reset_seeds}
    streams = {
        "validation": {x for s in seeds for x in data.validation_reset_seeds(s, n)},
        "test": {x for s in seeds for x in data.test_reset_seeds(s, n)},
        "grading": {x for s in seeds for x in data.grading_reset_seeds(s, n)},
        "deterministic study": of(deterministic.DET_STREAM),
        "demonstrations": shipped | of(data.DATA_STREAM, 2 * n),
    }
    assert len(streams["test"]) == len(streams["validation"]) == len(streams["grading"])
    assert len(streams["test"]) == len(seeds) * n
    names = list(streams)
    for i, a in enumerate(names):
        for b in names[i + 1 :]:
            assert not streams[a] & streams[b], (a, b)
