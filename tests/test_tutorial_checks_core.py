"""The coursework checks of notebooks 00 and 01 accept the reference and reject wrong answers."""

import pytest
import torch

from toyexp import objectives
from tutorial.checks import objectives as obj_checks
from tutorial.checks import run, taxonomy


def pi(net, obs, x, t):
    return net(obs, x, torch.full((obs.shape[0],), float(t)))


def test_run_reports_unattempted_and_propagates_failures(capsys):
    def stub(*_):
        raise NotImplementedError

    assert run(taxonomy.check_sf_optimum, stub) is False
    assert "not attempted" in capsys.readouterr().out
    with pytest.raises(AssertionError):
        run(taxonomy.check_sf_optimum, lambda o: o.sign())


def test_regression_loss_check():
    reference = objectives.get("regression").loss
    taxonomy.check_regression_loss(lambda net, obs, act: reference(net, obs, act))
    with pytest.raises(AssertionError, match="action dimension"):
        taxonomy.check_regression_loss(
            lambda net, obs, act: reference(net, obs, act) / act.shape[1]
        )
    with pytest.raises(AssertionError, match="differentiable"):
        taxonomy.check_regression_loss(lambda net, obs, act: reference(net, obs, act).detach())


def test_sf_optimum_and_components_checks():
    taxonomy.check_sf_optimum(lambda o: 0.7 * o)
    with pytest.raises(AssertionError, match="mode"):
        taxonomy.check_sf_optimum(lambda o: torch.ones_like(o))
    with pytest.raises(AssertionError):
        taxonomy.check_sf_optimum(lambda o: 0.5 * o)
    truth = {n: dict(objectives.get(n).COMPONENTS) for n in ("residual_regression", "mip_nosup")}
    taxonomy.check_components(lambda: truth)
    wrong = {k: dict(v) for k, v in truth.items()}
    wrong["mip_nosup"]["supervised_iteration"] = True  # the Section 4.2 remark's reading
    with pytest.raises(AssertionError, match="supervised_iteration"):
        taxonomy.check_components(lambda: wrong)


def test_mip_checks():
    mip = objectives.get("mip")
    obj_checks.check_mip_loss(lambda net, obs, act, g: mip.loss(net, obs, act, generator=g))
    with pytest.raises(AssertionError, match="only the first term"):
        obj_checks.check_mip_loss(
            lambda net, obs, act, g: objectives.get("regression").loss(net, obs, act)
        )
    with pytest.raises(AssertionError):  # MIP-Dagger's targets are not MIP's
        obj_checks.check_mip_loss(
            lambda net, obs, act, g: objectives.get("mip_dagger").loss(net, obs, act, generator=g)
        )
    obj_checks.check_mip_sample(lambda net, obs, shape: mip.sample(net, obs, shape))

    def unscaled(net, obs, shape):
        return pi(net, obs, mip.sample(net, obs, shape, nfe=1), 0.9)

    with pytest.raises(AssertionError, match="t\\* \\* a0_hat"):
        obj_checks.check_mip_sample(unscaled)


def test_sf_integrator_check():
    sf = objectives.get("straight_flow")

    def reference(net, obs, z, nfe):
        a = z
        for k in range(nfe):
            s, t = k / nfe, (k + 1) / nfe
            a = (t - s) / (1 - s) * pi(net, obs, s * a, 0.0) + (1 - t) / (1 - s) * a
        return a

    obj_checks.check_sf_integrator(reference)

    def fed_a_s(net, obs, z, nfe):  # the network fed a_s instead of s * a_s
        a = z
        for k in range(nfe):
            s, t = k / nfe, (k + 1) / nfe
            a = (t - s) / (1 - s) * pi(net, obs, a, 0.0) + (1 - t) / (1 - s) * a
        return a

    with pytest.raises(AssertionError):
        obj_checks.check_sf_integrator(fed_a_s)
    with pytest.raises(AssertionError):
        obj_checks.check_sf_integrator(lambda net, obs, z, nfe: sf.sample(net, obs, 3, nfe=1))
