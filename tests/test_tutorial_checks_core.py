"""The coursework checks of notebooks 00 and 01 accept the reference, reject wrong answers and
reject answers that delegate to the library (the labs are written from scratch)."""

import pytest
import torch

from toyexp.gcp import objectives
from tutorial.checks import guard, run, taxonomy
from tutorial.checks import objectives as obj_checks

# --- reference answers, written from scratch as in tutorial/solutions/ ----------------------


def pi(net, obs, x, t):
    return net(obs, x, torch.full((obs.shape[0],), float(t)))


def sq(pred, target):
    return (pred - target).square().flatten(1).sum(dim=1).mean()


def regression_loss(net, obs, act):
    return sq(pi(net, obs, torch.zeros_like(act), 0.0), act)


def flow_loss(net, obs, act, generator):
    z = torch.randn(act.shape, generator=generator)
    t = torch.rand(act.shape[0], generator=generator)
    t_ = t.view(-1, *([1] * (act.dim() - 1)))
    return sq(net(obs, t_ * act + (1 - t_) * z, t), act - z)


@torch.no_grad()
def flow_sample(net, obs, act_shape, nfe, generator):
    a = torch.randn((obs.shape[0], *act_shape), generator=generator)
    for k in range(nfe):
        a = a + pi(net, obs, a, k / nfe) / nfe
    return a


def mip_loss(net, obs, act, generator, t_star=0.9):
    z = torch.randn(act.shape, generator=generator)
    first = pi(net, obs, torch.zeros_like(act), 0.0)
    second = pi(net, obs, t_star * act + (1 - t_star) * z, t_star)
    return sq(first, act) + sq(second, act)


@torch.no_grad()
def mip_sample(net, obs, act_shape, t_star=0.9):
    a0 = pi(net, obs, torch.zeros(obs.shape[0], *act_shape), 0.0)
    return pi(net, obs, t_star * a0, t_star)


def sf_integrate(net, obs, z, nfe):
    a = z
    for k in range(nfe):
        s, t = k / nfe, (k + 1) / nfe
        a = (t - s) / (1 - s) * pi(net, obs, s * a, 0.0) + (1 - t) / (1 - s) * a
    return a


# --- the runner and the delegation guard ----------------------------------------------------


def test_run_reports_unattempted_and_propagates_failures(capsys):
    def stub(*_):
        raise NotImplementedError

    assert run(taxonomy.check_sf_l1_optimum, stub) is False
    assert "not attempted" in capsys.readouterr().out
    with pytest.raises(AssertionError):
        run(taxonomy.check_sf_l1_optimum, lambda o: 0.7 * o)


def test_guard_sees_globals_closures_and_runtime_calls():
    mip = objectives.get("mip")

    def through_closure(net, obs, act, g):
        return mip.loss(net, obs, act, generator=g)

    assert guard.reaches(through_closure, obj_checks.LAB) == ["mip is toyexp.gcp.objectives.mip"]
    assert guard.reaches(mip_loss, obj_checks.LAB) == []

    def at_runtime(net, obs, act, g):  # no import statement, no global: only the hook sees it
        import importlib

        module = importlib.import_module("toyexp.gcp.objectives." + "mip")
        return getattr(module, "lo" + "ss")(net, obs, act, generator=g)

    net, obs, act = obj_checks._setup(0)
    with pytest.raises(AssertionError, match="calls the library .*mip.loss.* at run time"):
        guard.call_without(at_runtime, obj_checks.LAB, net, obs, act, torch.Generator(), what="it")
    # the hook is lifted afterwards
    assert torch.isfinite(mip.loss(net, obs, act, generator=torch.Generator().manual_seed(0))).all()


# --- notebook 00 ----------------------------------------------------------------------------


def test_regression_loss_check():
    taxonomy.check_regression_loss(regression_loss)
    with pytest.raises(AssertionError, match="action dimension"):
        taxonomy.check_regression_loss(
            lambda net, obs, act: regression_loss(net, obs, act) / act.shape[1]
        )
    with pytest.raises(AssertionError, match="differentiable"):
        taxonomy.check_regression_loss(
            lambda net, obs, act: regression_loss(net, obs, act).detach()
        )
    with pytest.raises(AssertionError, match="library"):
        taxonomy.check_regression_loss(
            lambda net, obs, act: objectives.get("regression").loss(net, obs, act)
        )


def test_sf_l1_optimum_check():
    taxonomy.check_sf_l1_optimum(lambda o: torch.sign(o))
    with pytest.raises(AssertionError, match="squared"):
        taxonomy.check_sf_l1_optimum(lambda o: 0.7 * o)
    with pytest.raises(AssertionError, match="minority"):
        taxonomy.check_sf_l1_optimum(lambda o: -torch.sign(o))
    with pytest.raises(AssertionError):
        taxonomy.check_sf_l1_optimum(lambda o: torch.ones_like(o))


def test_components_check():
    truth = {n: dict(objectives.get(n).COMPONENTS) for n in ("residual_regression", "mip_nosup")}
    truth["noisy_obs_regression"] = {
        "distributional": False,
        "stochasticity": True,
        "supervised_iteration": False,
    }
    truth["three_pass_rr"] = {
        "distributional": False,
        "stochasticity": False,
        "supervised_iteration": True,
    }
    taxonomy.check_components(lambda: truth)
    for name, key in [
        ("mip_nosup", "supervised_iteration"),  # the Section 4.2 remark's reading
        ("noisy_obs_regression", "stochasticity"),
        ("three_pass_rr", "supervised_iteration"),
    ]:
        wrong = {k: dict(v) for k, v in truth.items()}
        wrong[name][key] = not wrong[name][key]
        with pytest.raises(AssertionError, match=key):
            taxonomy.check_components(lambda wrong=wrong: wrong)
    with pytest.raises(AssertionError, match="missing"):
        taxonomy.check_components(lambda: {k: truth[k] for k in ("residual_regression",)})

    def looked_up():  # reads the library's COMPONENTS instead of applying the definitions
        out = {k: truth[k] for k in ("noisy_obs_regression", "three_pass_rr")}
        return out | {n: dict(objectives.get(n).COMPONENTS) for n in taxonomy.LIBRARY_NAMES}

    with pytest.raises(AssertionError, match="calls the library"):
        taxonomy.check_components(looked_up)


# --- notebook 01: the flow-matching lab -----------------------------------------------------


def test_flow_loss_and_sample_checks():
    obj_checks.check_flow_loss(flow_loss)
    obj_checks.check_flow_sample(flow_sample)
    # the references agree with the library's flow objective
    net, obs, act = obj_checks._setup(0)
    library = objectives.get("flow")
    assert torch.allclose(
        flow_loss(net, obs, act, torch.Generator().manual_seed(3)),
        library.loss(net, obs, act, generator=torch.Generator().manual_seed(3)).mean(),
    )  # the lab's loss is the batch mean of the library's per-sample losses
    assert torch.allclose(
        flow_sample(net, obs, (3,), 4, torch.Generator().manual_seed(3)),
        library.sample(net, obs, 3, nfe=4, generator=torch.Generator().manual_seed(3)),
    )

    def wrong_sign(net, obs, act, g):
        z = torch.randn(act.shape, generator=g)
        t = torch.rand(act.shape[0], generator=g)
        t_ = t.view(-1, *([1] * (act.dim() - 1)))
        return sq(net(obs, t_ * act + (1 - t_) * z, t), z - act)

    def reversed_interpolant(net, obs, act, g):
        z = torch.randn(act.shape, generator=g)
        t = torch.rand(act.shape[0], generator=g)
        t_ = t.view(-1, *([1] * (act.dim() - 1)))
        return sq(net(obs, t_ * z + (1 - t_) * act, t), act - z)

    with pytest.raises(AssertionError, match="not z - a"):
        obj_checks.check_flow_loss(wrong_sign)
    with pytest.raises(AssertionError, match="I_t"):
        obj_checks.check_flow_loss(reversed_interpolant)
    with pytest.raises(AssertionError, match="library"):
        obj_checks.check_flow_loss(
            lambda net, obs, act, g: objectives.get("flow").loss(net, obs, act, generator=g)
        )

    @torch.no_grad()
    def end_of_step_time(net, obs, act_shape, nfe, g):
        a = torch.randn((obs.shape[0], *act_shape), generator=g)
        for k in range(nfe):
            a = a + pi(net, obs, a, (k + 1) / nfe) / nfe
        return a

    with pytest.raises(AssertionError, match="nfe"):
        obj_checks.check_flow_sample(end_of_step_time)
    with pytest.raises(AssertionError, match="library"):
        obj_checks.check_flow_sample(
            lambda net, obs, shape, nfe, g: objectives.get("flow").sample(
                net, obs, shape, nfe=nfe, generator=g
            )
        )


@pytest.mark.slow
def test_flow_lab_trains_and_grades_the_modes():
    obj_checks.check_flow_lab(flow_loss, flow_sample)
    # one Euler step reads out the mean velocity: samples between the modes
    with pytest.raises(AssertionError, match="between the modes"):
        obj_checks.grade_trained_flow(
            flow_loss, lambda net, obs, shape, nfe, g: flow_sample(net, obs, shape, 1, g)
        )

    def uniform_t_to_half(net, obs, act, g):  # trained on t < 0.5 only: the field is wrong later
        z = torch.randn(act.shape, generator=g)
        t = 0.5 * torch.rand(act.shape[0], generator=g)
        t_ = t.view(-1, *([1] * (act.dim() - 1)))
        return sq(net(obs, t_ * act + (1 - t_) * z, t), act - z)

    with pytest.raises(AssertionError):
        obj_checks.check_flow_lab(uniform_t_to_half, flow_sample)


# --- notebook 01: the MIP lab ---------------------------------------------------------------


def test_mip_checks():
    obj_checks.check_mip_loss(mip_loss)
    with pytest.raises(AssertionError, match="only the first term"):
        obj_checks.check_mip_loss(lambda net, obs, act, g: regression_loss(net, obs, act))

    def dagger_targets(net, obs, act, g):  # MIP-Dagger's first-pass target t* a
        z = torch.randn(act.shape, generator=g)
        first = pi(net, obs, torch.zeros_like(act), 0.0)
        second = pi(net, obs, 0.9 * first.detach() + 0.1 * z, 0.9)
        return sq(first, 0.9 * act) + sq(second, act)

    with pytest.raises(AssertionError, match="interpolant"):
        obj_checks.check_mip_loss(dagger_targets)
    with pytest.raises(AssertionError, match="library"):
        obj_checks.check_mip_loss(
            lambda net, obs, act, g: objectives.get("mip").loss(net, obs, act, generator=g)
        )

    obj_checks.check_mip_sample(mip_sample)

    def unscaled(net, obs, shape):
        a0 = pi(net, obs, torch.zeros(obs.shape[0], *shape), 0.0)
        return pi(net, obs, a0, 0.9)

    with pytest.raises(AssertionError, match="t\\* \\* a0_hat"):
        obj_checks.check_mip_sample(unscaled)
    with pytest.raises(AssertionError, match="library"):
        obj_checks.check_mip_sample(
            lambda net, obs, shape: objectives.get("mip").sample(net, obs, shape)
        )


@pytest.mark.slow
def test_mip_lab_trains_and_matches_the_reference():
    obj_checks.check_mip_lab(mip_loss, mip_sample)

    @torch.no_grad()
    def first_pass_only(net, obs, shape):
        return pi(net, obs, torch.zeros(obs.shape[0], *shape), 0.0)

    with pytest.raises(AssertionError, match="library gives"):
        obj_checks.grade_trained_mip(mip_loss, first_pass_only)


def test_sf_integrator_check():
    obj_checks.check_sf_integrator(sf_integrate)

    def fed_a_s(net, obs, z, nfe):  # the network fed a_s instead of s * a_s
        a = z
        for k in range(nfe):
            s, t = k / nfe, (k + 1) / nfe
            a = (t - s) / (1 - s) * pi(net, obs, a, 0.0) + (1 - t) / (1 - s) * a
        return a

    with pytest.raises(AssertionError):
        obj_checks.check_sf_integrator(fed_a_s)
    with pytest.raises(AssertionError, match="library"):
        obj_checks.check_sf_integrator(
            lambda net, obs, z, nfe: objectives.get("straight_flow").sample(
                net, obs, 3, nfe=nfe, noise="gaussian"
            )
        )
