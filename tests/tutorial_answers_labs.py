"""Wrong answers and shortcuts for the graders of notebooks 00 (taxonomy) and 01 (the
from-scratch labs), and their rows of
``test_tutorial_graders.GRADERS``: check -> (reference, [(wrong answer, the hint it must
show)], [(shortcut, the refusal it must show)])."""

import torch
from test_tutorial_checks_core import (
    flow_loss,
    flow_sample,
    mip_loss,
    mip_sample,
    pi,
    regression_loss,
    sf_integrate,
    sq,
)

from toyexp.gcp import objectives
from tutorial.checks import objectives as oc
from tutorial.checks import taxonomy as tx

LIBRARY = "uses the library|calls the library"

# --- 00: taxonomy ---------------------------------------------------------------------------


def regression_fed_the_action(net, obs, act):  # the target leaks into the input
    return sq(pi(net, obs, act, 0.0), act)


def regression_imported(net, obs, act):
    from toyexp.gcp.objectives.regression import loss

    return loss(net, obs, act)


def regression_from_shared_helpers(net, obs, act):
    from toyexp.gcp.objectives._common import at_time, error

    return error(at_time(net, obs, torch.zeros_like(act), 0.0), act, "l2")


def l1_optimum_trained(o):  # "without training anything": training is the shortcut
    from toyexp import population
    from toyexp.gcp import nets, train

    obs, act = population.bimodal_data(2048, torch.Generator().manual_seed(0))
    net = nets.ConditionalMLP(1, 1, hidden=32, depth=1)
    train.fit("straight_flow", net, obs, act, steps=200, batch_size=256, lr=2e-3, norm="l1",
              progress=False)  # fmt: skip
    return objectives.get("straight_flow").sample(net, o, 1)


#: the answer, read here once (outside the guard): the reference returns a copy of it
TRUTH = {n: dict(objectives.get(n).COMPONENTS) for n in tx.LIBRARY_NAMES} | tx.NOTEBOOK_OBJECTIVES


def _truth_components():
    return {n: dict(v) for n, v in TRUTH.items()}


def _flipped(name, key):
    def components():
        out = _truth_components()
        out[name][key] = not out[name][key]
        return out

    return components


def components_looked_up():
    out = {k: dict(v) for k, v in tx.NOTEBOOK_OBJECTIVES.items()}
    return out | {n: dict(objectives.get(n).COMPONENTS) for n in tx.LIBRARY_NAMES}


# --- 01: the labs ---------------------------------------------------------------------------


def _flow_loss_with(velocity, interpolant, t_first=False):
    def loss(net, obs, act, g):
        if t_first:
            t = torch.rand(act.shape[0], generator=g)
            z = torch.randn(act.shape, generator=g)
        else:
            z = torch.randn(act.shape, generator=g)
            t = torch.rand(act.shape[0], generator=g)
        t_ = t.view(-1, *([1] * (act.dim() - 1)))
        return sq(net(obs, interpolant(t_, act, z), t), velocity(act, z))

    return loss


flow_wrong_sign = _flow_loss_with(lambda a, z: z - a, lambda t, a, z: t * a + (1 - t) * z)
flow_reversed_interpolant = _flow_loss_with(lambda a, z: a - z, lambda t, a, z: t * z + (1 - t) * a)
flow_t_before_z = _flow_loss_with(lambda a, z: a - z, lambda t, a, z: t * a + (1 - t) * z, True)


def flow_loss_imported(net, obs, act, g):
    from toyexp.gcp.objectives import flow

    return flow.loss(net, obs, act, generator=g)


def _euler(step_time, step_size, start=torch.randn):
    @torch.no_grad()
    def sample(net, obs, act_shape, nfe, g):
        a = start((obs.shape[0], *act_shape), generator=g)
        for k in range(nfe):
            a = a + pi(net, obs, a, step_time(k, nfe)) * step_size(nfe)
        return a

    return sample


flow_end_of_step_time = _euler(lambda k, n: (k + 1) / n, lambda n: 1 / n)
flow_unit_steps = _euler(lambda k, n: k / n, lambda n: 1.0)
flow_from_zero = _euler(
    lambda k, n: k / n, lambda n: 1 / n, lambda shape, generator: torch.zeros(shape)
)


def flow_sample_library(net, obs, shape, nfe, g):
    return objectives.get("flow").sample(net, obs, shape, nfe=nfe, generator=g)


def mip_first_term_only(net, obs, act, g):
    return regression_loss(net, obs, act)


def mip_dagger_targets(net, obs, act, g):  # MIP-Dagger's first-pass target t* a
    z = torch.randn(act.shape, generator=g)
    first = pi(net, obs, torch.zeros_like(act), 0.0)
    second = pi(net, obs, 0.9 * first.detach() + 0.1 * z, 0.9)
    return sq(first, 0.9 * act) + sq(second, act)


def mip_without_noise(net, obs, act, g):  # the second pass fed t* a: no noise term
    torch.randn(act.shape, generator=g)
    first = pi(net, obs, torch.zeros_like(act), 0.0)
    return sq(first, act) + sq(pi(net, obs, 0.9 * act, 0.9), act)


def mip_loss_library(net, obs, act, g):
    return objectives.get("mip").loss(net, obs, act, generator=g)


@torch.no_grad()
def mip_unscaled(net, obs, shape):
    return pi(net, obs, pi(net, obs, torch.zeros(obs.shape[0], *shape), 0.0), 0.9)


@torch.no_grad()
def mip_first_pass_only(net, obs, shape):
    return pi(net, obs, torch.zeros(obs.shape[0], *shape), 0.0)


@torch.no_grad()
def mip_second_pass_at_zero(net, obs, shape):
    return pi(net, obs, 0.9 * pi(net, obs, torch.zeros(obs.shape[0], *shape), 0.0), 0.0)


def mip_sample_imported(net, obs, shape):
    from toyexp.gcp.objectives.mip import sample

    return sample(net, obs, shape)


def _sf_with(fed, time):
    def integrate(net, obs, z, nfe):
        a = z
        for k in range(nfe):
            s, t = k / nfe, (k + 1) / nfe
            a = (t - s) / (1 - s) * pi(net, obs, fed(s, a), time(s)) + (1 - t) / (1 - s) * a
        return a

    return integrate


sf_fed_a_s = _sf_with(lambda s, a: a, lambda s: 0.0)
sf_time_s = _sf_with(lambda s, a: s * a, lambda s: s)


def sf_library(net, obs, z, nfe):
    return objectives.get("straight_flow").sample(net, obs, 3, nfe=nfe, noise="gaussian")


ROWS = {
    tx.check_regression_loss: (
        regression_loss,
        [
            (lambda net, obs, act: regression_loss(net, obs, act) / act.shape[1], "action dim"),
            (lambda net, obs, act: regression_loss(net, obs, act).detach(), "differentiable"),
            (regression_fed_the_action, "loss .* != "),
        ],
        [
            (lambda net, obs, act: objectives.get("regression").loss(net, obs, act), LIBRARY),
            (regression_imported, "imports toyexp.gcp.objectives.regression"),
            (regression_from_shared_helpers, "imports toyexp.gcp.objectives._common"),
        ],
    ),
    tx.check_sf_l1_optimum: (
        torch.sign,
        [
            (lambda o: 0.7 * o, "squared"),
            (lambda o: -torch.sign(o), "minority mode"),
            (lambda o: torch.ones_like(o), "not the L1 optimum"),
        ],
        [(l1_optimum_trained, "imports population from toyexp")],
    ),
    tx.check_components: (
        _truth_components,
        [
            (_flipped("mip_nosup", "supervised_iteration"), "supervised_iteration"),
            (_flipped("noisy_obs_regression", "stochasticity"), "stochasticity"),
            (_flipped("three_pass_rr", "supervised_iteration"), "supervised_iteration"),
        ],
        [(components_looked_up, "calls the library .*COMPONENTS")],
    ),
    oc.check_flow_loss: (
        flow_loss,
        [
            (flow_wrong_sign, "a - z, not z - a"),
            (flow_reversed_interpolant, "I_t = t a"),
            (flow_t_before_z, "draw z, then t"),
        ],
        [
            (
                lambda net, obs, act, g: objectives.get("flow").loss(net, obs, act, generator=g),
                LIBRARY,
            ),  # fmt: skip
            (flow_loss_imported, "imports flow from toyexp.gcp.objectives"),
        ],
    ),
    oc.check_flow_sample: (
        flow_sample,
        [
            (flow_end_of_step_time, "start of each step"),
            (flow_unit_steps, "h = 1/nfe"),
            (flow_from_zero, "wrong result for nfe"),
        ],
        [(flow_sample_library, LIBRARY)],
    ),
    oc.check_mip_loss: (
        mip_loss,
        [
            (mip_first_term_only, "only the first term"),
            (mip_dagger_targets, "both terms target a"),
            (mip_without_noise, "interpolant t\\* a \\+ \\(1 - t\\*\\) z"),
        ],
        [(mip_loss_library, LIBRARY)],
    ),
    oc.check_mip_sample: (
        mip_sample,
        [
            (mip_unscaled, "t\\* \\* a0_hat"),
            (mip_first_pass_only, "not pi\\(o, t\\* pi\\(o, 0, 0\\), t\\*\\)"),
            (mip_second_pass_at_zero, "not pi\\(o, t\\* pi\\(o, 0, 0\\), t\\*\\)"),
        ],
        [
            (lambda net, obs, shape: objectives.get("mip").sample(net, obs, shape), LIBRARY),
            (mip_sample_imported, "imports sample from toyexp.gcp.objectives.mip"),
        ],
    ),
    oc.check_sf_integrator: (
        sf_integrate,
        [(sf_fed_a_s, "wrong result for nfe"), (sf_time_s, "wrong result for nfe")],
        [(sf_library, LIBRARY)],
    ),
}
