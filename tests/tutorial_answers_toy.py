"""Wrong answers and shortcuts for the graders of notebooks 02 (sin(1/x)) and 03 (manifold
adherence: the lab and the appendix's practice exercises), and their rows of
``test_tutorial_graders.GRADERS``: check -> (reference, [(wrong answer, the hint it must
show)], [(shortcut, the refusal it must show)])."""

import math

import torch
from test_tutorial_checks_toy import (
    band_mse,
    empirical_lipschitz,
    lie_projection_error,
    pass_through,
    periods_in_band,
    report_cosine_of_truth,
    residual_fraction,
    span_projector,
    training_offset,
)

from toyexp.gcp import objectives
from toyexp.tasks import lie, projection, sin_inverse
from tutorial.checks import expressivity as ex
from tutorial.checks import manifold as mf

LIBRARY = "uses the library|calls the library"

# --- 02 and 03: toy tasks -------------------------------------------------------------------


def band_mse_abs(pred, data, low, high):
    x = data.eval_obs[:, 0].abs()
    mask = (x >= low) & (x < high)
    return (pred - data.eval_act)[mask].abs().mean().item()


def band_mse_signed_x(pred, data, low, high):  # the band on x, not |x|
    x = data.eval_obs[:, 0]
    mask = (x >= low) & (x < high)
    return ((pred - data.eval_act)[mask] ** 2).mean().item()


def band_mse_library(pred, data, low, high):
    return sin_inverse.evaluate(pred, data)["mse_high" if high <= 0.1 else "mse_smooth"]


def lipschitz_mean_slope(y, x):
    return ((y[1:] - y[:-1]).abs() / (x[1:] - x[:-1]).abs()).mean().item()


def lipschitz_without_spacing(y, x):
    return (y[1:] - y[:-1]).abs().max().item()


def periods_forgetting_two_pi(low, high):
    return 1 / low - 1 / high


def periods_in_x(low, high):  # the x-range, not the u = 1/x range
    return (high - low) / (2 * math.pi)


def periods_by_the_checks_count(low, high):
    from tutorial.checks.expressivity import zero_crossings

    return zero_crossings(low, high) / 2


def residual_over_projected_norm(v, p):
    return (v - v @ p.T).norm(dim=1) / (v @ p.T).norm(dim=1)


def fraction_inside(v, p):
    return (v @ p.T).norm(dim=1) / v.norm(dim=1)


def sum_of_projectors(p1, p2, rank):
    return p1 + p2


def projector_of_the_first(p1, p2, rank):
    u, _, _ = torch.linalg.svd(p1)
    return u[:, :rank] @ u[:, :rank].T


def lie_error_unnormalised(pred, axes):
    along = (pred * axes).sum(-1, keepdim=True) * axes
    return (pred - along).norm(dim=-1)


def lie_fraction_along(pred, axes):
    return (pred * axes).sum(-1).abs() / pred.norm(dim=-1)


def lie_error_from_per_component(pred, axes):
    return lie.per_component(pred, axes)


def report_cosine_signed(data):
    return 1.0  # the plain cosine of the truth, not the report's unsigned-axis one


def report_cosine_of_weights(data):
    return data.info["weights"].mean().item()


def report_cosine_library(data):
    return lie.evaluate(data.eval_act, data)["cos_axis"]


# --- 03's lab: what a second pass lets through ----------------------------------------------


def _first_and_second(net, obs, t_star):
    b = obs.shape[0]
    a0 = net(obs, torch.zeros(b, 2), torch.zeros(b))
    return a0, (lambda x: net(obs, x, torch.full((b,), t_star)))


@torch.no_grad()
def pass_through_unnormalised(net, obs, eps, t_star=0.9):  # ||change||, not per unit of delta
    a0, second = _first_and_second(net, obs, t_star)
    n = a0 / a0.norm(dim=1, keepdim=True)
    base = second(t_star * a0)
    return torch.stack([(second(t_star * (a0 + s * eps * n)) - base).norm(dim=1)
                        for s in (1, -1)]).mean().item()  # fmt: skip


@torch.no_grad()
def pass_through_added_after_scaling(net, obs, eps, t_star=0.9):  # t* a0 + delta
    a0, second = _first_and_second(net, obs, t_star)
    n = a0 / a0.norm(dim=1, keepdim=True)
    base = second(t_star * a0)
    return torch.stack([(second(t_star * a0 + s * eps * n) - base).norm(dim=1) / eps
                        for s in (1, -1)]).mean().item()  # fmt: skip


@torch.no_grad()
def pass_through_along_the_circle(net, obs, eps, t_star=0.9):  # the tangent, not the normal
    a0, second = _first_and_second(net, obs, t_star)
    n = a0 / a0.norm(dim=1, keepdim=True)
    u = torch.stack([-n[:, 1], n[:, 0]], dim=1)
    base = second(t_star * a0)
    return torch.stack([(second(t_star * (a0 + s * eps * u)) - base).norm(dim=1) / eps
                        for s in (1, -1)]).mean().item()  # fmt: skip


@torch.no_grad()
def pass_through_by_the_sampler(net, obs, eps, t_star=0.9):  # MIP's sampler and its perturb hook
    mip = objectives.get("mip")
    a0 = mip.sample(net, obs, 2, nfe=1)
    n = a0 / a0.norm(dim=1, keepdim=True)
    base = mip.sample(net, obs, 2)
    return torch.stack([(mip.sample(net, obs, 2, perturb=lambda a, s=s: a + s * eps * n) - base)
                        .norm(dim=1) / eps for s in (1, -1)]).mean().item()  # fmt: skip


def pass_through_with_the_probe(net, obs, eps, t_star=0.9):  # an import inside the answer
    from minipusht.policies.probe import off_manifold_norm

    return off_manifold_norm(net(obs, torch.zeros(len(obs), 2), torch.zeros(len(obs))), None)


def offset_from_the_unit_circle(name, act, generator, t_star=0.9):
    noise = torch.randn(act.shape, generator=generator) if name == "mip" else 0
    return ((t_star * act + (1 - t_star) * noise).norm(dim=1) - 1).abs()


def offset_with_noise_for_rr(name, act, generator, t_star=0.9):  # RR given MIP's input
    x = t_star * act + (1 - t_star) * torch.randn(act.shape, generator=generator)
    return (x.norm(dim=1) - t_star).abs()


def offset_with_unscaled_noise(name, act, generator, t_star=0.9):
    noise = torch.randn(act.shape, generator=generator) if name == "mip" else 0
    return ((t_star * act + noise).norm(dim=1) - t_star).abs()


def offset_signed(name, act, generator, t_star=0.9):  # || x || - t*, negative inside
    noise = torch.randn(act.shape, generator=generator) if name == "mip" else 0
    return (t_star * act + (1 - t_star) * noise).norm(dim=1) - t_star


def offset_read_off_the_library(name, act, generator, t_star=0.9):  # the grader's own spy
    seen = {}

    def spy(obs, x, t):
        if t[0] > 0:
            seen["x"] = x
        return torch.zeros_like(x)

    objectives.get(name).loss(spy, torch.zeros(len(act), 1), act, generator=generator)
    return (seen["x"].norm(dim=1) - t_star).abs()


def offset_by_the_graders_reference(name, act, generator, t_star=0.9):
    return (mf.second_pass_input(name, act, 0).norm(dim=1) - t_star).abs()


ROWS = {
    ex.check_band_mse: (
        band_mse,
        [(band_mse_abs, "average \\(pred - truth\\)\\^2"), (band_mse_signed_x, "\\|x\\| < 0.1")],
        [(band_mse_library, "sin_inverse is toyexp.tasks.sin_inverse")],
    ),
    ex.check_empirical_lipschitz: (
        empirical_lipschitz,
        [(lipschitz_mean_slope, "take the maximum"), (lipschitz_without_spacing, "slope 2.5")],
        [(sin_inverse.lipschitz, "uses the library")],
    ),
    ex.check_periods_in_band: (
        periods_in_band,
        [(periods_forgetting_two_pi, "u-range"), (periods_in_x, "u = 1/x")],
        [(periods_by_the_checks_count, "imports zero_crossings")],
    ),
    mf.check_residual_fraction: (
        residual_fraction,
        [(residual_over_projected_norm, "not \\|\\|P v\\|\\|"), (fraction_inside, "1/sqrt\\(2\\)")],
        [(lambda v, p: projection.residual_ratio(v, p), "projection.residual_ratio is")],
    ),
    mf.check_span_projector: (
        span_projector,
        [(sum_of_projectors, "P @ P = P"), (projector_of_the_first, "not the projector onto")],
        [(projection.span_projector, "uses the library")],
    ),
    mf.check_lie_projection_error: (
        lie_projection_error,
        [(lie_error_unnormalised, "divide the rest"), (lie_fraction_along, "Remove the component")],
        [
            (lie_error_from_per_component, "lie is toyexp.tasks.lie"),
            (lambda pred, axes: projection.residual_ratio(pred, axes), "residual_ratio is"),
        ],
    ),
    mf.check_pass_through: (
        pass_through,
        [
            (pass_through_unnormalised, "divide by \\|\\|delta\\|\\| = eps"),
            (pass_through_added_after_scaling, "not t\\* a0 \\+ delta"),
            (pass_through_along_the_circle, "perturb off it, along the normal"),
        ],
        [
            (pass_through_by_the_sampler, "calls the library \\(toyexp.gcp.objectives.mip.sample"),
            (pass_through_with_the_probe, "imports off_manifold_norm from minipusht.policies"),
        ],
    ),
    mf.check_training_offset: (
        training_offset,
        [
            (offset_from_the_unit_circle, "not around the unit circle"),
            (offset_with_noise_for_rr, "\\[residual_regression\\] RR's second pass .* no noise"),
            (offset_with_unscaled_noise, "\\(1 - t\\*\\) z, not z"),
            (offset_signed, "a distance is never negative"),
        ],
        [
            (offset_read_off_the_library, "calls the library \\(toyexp.gcp.objectives.mip.loss"),
            (offset_by_the_graders_reference, "calls the library"),
        ],
    ),
    mf.check_report_cosine_of_truth: (
        report_cosine_of_truth,
        [(report_cosine_signed, "\\+1 or -1"), (report_cosine_of_weights, "\\+1 or -1")],
        [(report_cosine_library, "lie is toyexp.tasks.lie")],
    ),
}
