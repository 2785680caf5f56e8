"""The coursework checks of notebooks 06 and 07 accept the reference answers and reject
typical wrong ones with a hint."""

import numpy as np
import pytest

from minipusht.policies.chunk import TrainConfig, make_samples
from minipusht.policies.probe import off_manifold_norm
from minipusht.studies.lipschitz import finite_difference_constant
from tutorial.checks import minipusht as checks


def test_chunk_samples_check():
    def reference(states, actions, n_obs, horizon):
        return make_samples(
            [(states, actions)],
            TrainConfig(obs="state", n_obs=n_obs, horizon=horizon, action_frame="absolute"),
        )

    checks.check_chunk_samples(reference)

    def newest_first(states, actions, n_obs, horizon):
        obs, act = reference(states, actions, n_obs, horizon)
        return obs[:, ::-1], act

    with pytest.raises(AssertionError, match="oldest first"):
        checks.check_chunk_samples(newest_first)


def test_off_manifold_norm_check():
    checks.check_off_manifold_norm(off_manifold_norm)
    with pytest.raises(AssertionError, match="not nothing"):
        checks.check_off_manifold_norm(lambda pred, nb: np.linalg.norm(pred, axis=1))


def test_finite_difference_constant_check():
    checks.check_finite_difference_constant(finite_difference_constant)

    def mean_not_max(a, a_pert, o, o_pert):
        d = np.linalg.norm(a_pert - a[:, None], axis=-1)
        return float((d / np.linalg.norm(o_pert - o[:, None], axis=-1)).mean())

    with pytest.raises(AssertionError, match="max over perturbations"):
        checks.check_finite_difference_constant(mean_not_max)
