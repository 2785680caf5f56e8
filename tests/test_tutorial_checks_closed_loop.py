"""The graded build of notebook 07 (``tutorial.checks.closed_loop.check_off_manifold``): the
reference answer, written from scratch as in ``tutorial/solutions/``, passes on the hidden
states; the wrong answers and shortcuts of ``tutorial_answers_theory_pusht`` fail (graded there,
in ``test_tutorial_graders``); here, what those rows do not show."""

from types import SimpleNamespace

import numpy as np
import pytest
import torch

from tutorial.checks import closed_loop


def own_off_manifold(policy, demos, histories, k, generator):
    """The reference answer: neighbours by the normalised observation, the z-scored prediction's
    distance from the span of their z-scored chunks."""
    pred = demos.encode_chunks(policy.predict(histories, generator=generator))  # (B, 32)
    query = demos.encode_histories(histories)  # (B, 36)
    d2 = (query**2).sum(1)[:, None] - 2 * query @ demos.obs.T + (demos.obs**2).sum(1)[None]
    near = np.argsort(d2, axis=1)[:, :k]
    out = []
    for a, rows in zip(pred, demos.chunks[near], strict=True):
        coef = np.linalg.lstsq(rows.T, a, rcond=None)[0]
        out.append(np.linalg.norm(a - rows.T @ coef))
    return np.array(out)


def test_the_hidden_states_are_not_the_notebooks_and_every_case_grades_many():
    demos, histories, _ = closed_loop._hidden()
    assert closed_loop.HIDDEN_SEED != 0  # the notebook draws its states with seed 0
    for name, k in closed_loop.CASES:
        kept = closed_loop._case(k)[1]
        assert len(kept) >= len(histories) // 2, (name, k, len(kept))


def test_a_flow_answer_that_draws_its_own_noise_is_told_to_use_the_generator():
    def own_generator(policy, demos, histories, k, generator):
        return own_off_manifold(policy, demos, histories, k, torch.Generator().manual_seed(1))

    with pytest.raises(AssertionError, match="flow, k = 2.*generator you are given"):
        closed_loop.check_off_manifold(own_generator)


def test_states_with_repeated_neighbour_chunks_are_graded_at_the_least_squares_minimum():
    """Where the neighbours' chunks repeat (a paused agent), the library's norm
    (``probe.off_manifold_norm``, an SVD solver) is the least-squares minimum an answer finds, so
    those states are graded like the others."""
    demos, histories, dist = closed_loop._hidden()
    k, name = 8, "regression"
    near = np.argsort(dist, axis=1, kind="stable")[:, :k]
    sv = np.linalg.svd(demos.chunks[near], compute_uv=False)
    dependent = sv[:, -1] <= 1e-8 * sv[:, 0]
    assert dependent.any(), "the hidden draw has a repeated-chunk neighbourhood at k = 8"
    policy, some = closed_loop._policy(name), histories[dependent]
    library = closed_loop.library_norms(policy, demos, some, k, closed_loop._generator())
    svd = own_off_manifold(policy, demos, some, k, closed_loop._generator())
    # float32 predictions, float64 least squares: the two agree far below the grader's tolerance
    np.testing.assert_allclose(library, svd, rtol=1e-6, atol=1e-9)


def test_a_near_tie_at_rank_k_is_left_out(monkeypatch):
    """A float32 ranking (the library's) and a float64 one (an answer's) may order a near tie
    differently, and pick another neighbour: such a history is not graded."""
    fake = SimpleNamespace(chunks=np.random.default_rng(0).normal(size=(6, 4)))
    dist = np.array([[0.1, 0.2, 0.3, 0.3 + 1e-5, 0.9, 1.0], [0.1, 0.2, 0.3, 0.5, 0.9, 1.0]])
    monkeypatch.setattr(closed_loop, "_hidden", lambda: (fake, np.arange(2), dist))
    closed_loop._case.cache_clear()
    try:
        kept = closed_loop._case(3)[1]
    finally:
        closed_loop._case.cache_clear()
    assert kept.tolist() == [1]
