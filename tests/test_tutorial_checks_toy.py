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


@torch.no_grad()
def pass_through(net, obs, eps, t_star=0.9):
    b = obs.shape[0]
    a0 = net(obs, torch.zeros(b, 2), torch.zeros(b))
    n = a0 / a0.norm(dim=1, keepdim=True)  # the circle's normal at a0: off the manifold
    t = torch.full((b,), t_star)
    base = net(obs, t_star * a0, t)
    ratios = [(net(obs, t_star * (a0 + s * eps * n), t) - base).norm(dim=1) / eps for s in (1, -1)]
    return torch.stack(ratios).mean().item()


def training_offset(name, act, generator, t_star=0.9):
    if name == "mip":
        x = t_star * act + (1 - t_star) * torch.randn(act.shape, generator=generator)
    elif name == "residual_regression":
        x = t_star * act
    else:
        raise ValueError(f"unknown objective {name!r}; valid: mip, residual_regression")
    return (x.norm(dim=1) - t_star).abs()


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


@pytest.mark.parametrize(("k_normal", "k_along"), [(0.1, 0.9), (0.6, 1.0)])
def test_the_pass_through_reference_reads_a_known_response(k_normal, k_along):
    """The lab's reference ratio is the fraction of a first-pass error the network is built to
    keep: k_normal off the circle, k_along along it (exact up to float32 rounding, 1e-4)."""
    net = manifold.KnownResponse(k_normal, k_along)
    obs = torch.linspace(-0.95, 0.95, 64)[:, None]
    for eps in (0.05, 0.2):
        assert manifold._ratio(net, obs, eps) == pytest.approx(k_normal, rel=1e-4)
        assert manifold._ratio(net, obs, eps, direction="along") == pytest.approx(k_along, rel=1e-4)
        assert pass_through(net, obs, eps) == pytest.approx(k_normal, rel=1e-4)


def test_the_circle_toy_puts_each_observations_actions_on_an_arc_of_the_unit_circle():
    """``population.circle_data``, the lab's toy: unit-norm actions within the arc of half-width
    ``spread`` around angle pi o, filling it (none of 4000 uniform offsets comes within 2% of the
    edge with probability 0.98^4000 only), and the same data from the same seed."""
    from toyexp import population

    for spread in (population.CIRCLE_SPREAD, 0.2):
        obs, act = population.circle_data(4000, torch.Generator().manual_seed(0), spread)
        assert obs.shape == (4000, 1) and act.shape == (4000, 2)
        assert torch.allclose(act.norm(dim=1), torch.ones(4000), atol=1e-6)
        angle = torch.atan2(act[:, 1], act[:, 0]) - math.pi * obs[:, 0]
        offset = torch.remainder(angle + math.pi, 2 * math.pi) - math.pi  # wrapped to [-pi, pi)
        assert offset.abs().max() <= spread + 1e-5 and offset.abs().max() > 0.98 * spread
        again = population.circle_data(4000, torch.Generator().manual_seed(0), spread)
        assert torch.equal(again[1], act)
