"""Each coursework check of notebooks 02 and 03 rejects a wrong answer and accepts the
reference one (the answers written in ``tutorial/solutions/``)."""

import math

import pytest
import torch

from tutorial.checks import expressivity, manifold, run

# --- reference answers (as in the solutions notebooks) --------------------------------------


def band_mse(pred, data, low, high):
    x = data.eval_obs[:, 0].abs()
    mask = (x >= low) & (x < high)
    return ((pred - data.eval_act)[mask] ** 2).mean().item()


def empirical_lipschitz(y, x):
    return ((y[1:] - y[:-1]).abs() / (x[1:] - x[:-1]).abs()).max().item()


def periods_in_band(low, high):
    return (1 / low - 1 / high) / (2 * math.pi)


def residual_fraction(v, p):
    return (v - v @ p.T).norm(dim=1) / v.norm(dim=1)


def span_projector(p1, p2, rank):
    u, _, _ = torch.linalg.svd(torch.cat([p1, p2], dim=1))
    return u[:, :rank] @ u[:, :rank].T


def lie_projection_error(pred, axes):
    along = (pred * axes).sum(-1, keepdim=True) * axes
    return (pred - along).norm(dim=-1) / pred.norm(dim=-1)


def report_cosine_of_truth(data):
    return data.info["weights"].sign().mean().item()


# --- wrong answers (typical mistakes) -------------------------------------------------------


def band_mse_abs(pred, data, low, high):
    x = data.eval_obs[:, 0].abs()
    mask = (x >= low) & (x < high)
    return (pred - data.eval_act)[mask].abs().mean().item()


def lipschitz_mean_slope(y, x):
    return ((y[1:] - y[:-1]).abs() / (x[1:] - x[:-1]).abs()).mean().item()


def periods_forgetting_two_pi(low, high):
    return 1 / low - 1 / high


def residual_over_projected_norm(v, p):
    return (v - v @ p.T).norm(dim=1) / (v @ p.T).norm(dim=1)


def sum_of_projectors(p1, p2, rank):
    return p1 + p2


def lie_error_unnormalised(pred, axes):
    along = (pred * axes).sum(-1, keepdim=True) * axes
    return (pred - along).norm(dim=-1)


def report_cosine_signed(data):
    return 1.0  # the plain cosine of the truth, not the report's unsigned-axis one


CASES = [
    (expressivity.check_band_mse, band_mse, band_mse_abs),
    (expressivity.check_empirical_lipschitz, empirical_lipschitz, lipschitz_mean_slope),
    (expressivity.check_periods_in_band, periods_in_band, periods_forgetting_two_pi),
    (manifold.check_residual_fraction, residual_fraction, residual_over_projected_norm),
    (manifold.check_span_projector, span_projector, sum_of_projectors),
    (manifold.check_lie_projection_error, lie_projection_error, lie_error_unnormalised),
    (manifold.check_report_cosine_of_truth, report_cosine_of_truth, report_cosine_signed),
]


@pytest.mark.parametrize(("check", "right", "wrong"), CASES, ids=[c[0].__name__ for c in CASES])
def test_check_rejects_wrong_and_accepts_reference(check, right, wrong):
    with pytest.raises(AssertionError):
        check(wrong)
    assert run(check, right) is True


def test_untouched_stub_is_reported_not_failed(capsys):
    def stub(*args):
        raise NotImplementedError

    assert run(expressivity.check_band_mse, stub) is False
    assert "not attempted" in capsys.readouterr().out


def _lie_error_through_evaluate(pred, axes):
    from toyexp.tasks import lie

    return lie.per_component(pred, None)  # never reached: the library is masked


DELEGATED = [
    (expressivity.check_empirical_lipschitz, "sin_inverse.lipschitz"),
    (manifold.check_residual_fraction, "_common.residual_ratio"),
    (manifold.check_span_projector, "projection.span_projector"),
    (manifold.check_lie_projection_error, _lie_error_through_evaluate),
]


@pytest.mark.parametrize("check, answer", DELEGATED)
def test_check_rejects_an_answer_that_calls_the_library(check, answer):
    """The library's own function, or an answer that calls it at run time, fails the check
    with a message saying so (the labs are to be written, not looked up)."""
    import importlib

    if isinstance(answer, str):
        module, name = answer.rsplit(".", 1)
        answer = getattr(importlib.import_module(f"toyexp.tasks.{module}"), name)
    with pytest.raises(AssertionError, match="the library"):
        check(answer)
