"""Checks for the coursework of ``tutorial/01_objectives.ipynb``.

Two labs write an objective from scratch: flow matching (loss and Euler sampler) and MIP (its
two-pass loss and sampler). Each lab answer is graded twice: on fresh random inputs against a
reference, and by training a small network on the bimodal toy with the student's own loss and
reading it out with the student's own sampler. Every answer runs through ``guard.call_without``
against ``LAB``: an answer that is, names, imports or calls a library objective (or a function of
the objectives' shared modules) is rejected.
"""

import types

import torch

from toyexp import population
from toyexp.gcp import nets, objectives, train

from .guard import call_without, library_objectives

#: what every lab answer is graded against: the library's objectives and their shared modules
LAB = library_objectives(shared=False)
T_STAR = 0.9
#: observations at which the trained toys are read out, and their p(a = +1 | o)
PROBE = (-0.6, 0.0, 0.6)


def _setup(seed: int, act_shape=(3,)):
    gen = torch.Generator().manual_seed(seed)
    torch.manual_seed(seed)
    net = nets.ConditionalMLP(2, act_shape, hidden=16, depth=1)
    return net, torch.randn(8, 2, generator=gen), torch.randn(8, *act_shape, generator=gen)


def _pi(net, obs, x, t):
    return net(obs, x, torch.full((obs.shape[0],), float(t), dtype=x.dtype))


def _sq(pred, target):
    return (pred - target).square().flatten(1).sum(dim=1).mean()


def _as_objective(name: str, loss) -> types.ModuleType:
    """A stand-in objective module for ``train.fit`` whose loss is the student's. The lab's
    losses are batch means (a scalar, as the lab asks); ``fit`` takes per-sample losses
    ``(B,)``: the scalar repeated B times has the same mean and gradient, on ``fit``'s one path
    for this one network (``toyexp.gcp.train``)."""
    module = types.ModuleType(name)
    module.NAME = name
    module.loss = lambda net, obs, act, generator=None: loss(net, obs, act, generator).expand(
        obs.shape[0]
    )
    return module


def _toy(seed: int = 0):
    return population.bimodal_data(2048, torch.Generator().manual_seed(seed))


def _train(loss, steps: int, seed: int = 0):
    obs, act = _toy()
    torch.manual_seed(seed)
    net = nets.ConditionalMLP(1, 1, hidden=64, depth=2)
    config = train.OptimConfig(steps=steps, batch_size=256, lr=2e-3)
    train.fit(_as_objective("student", loss), net, (obs, act), config, seed=seed, progress=False)
    return net


# --- flow matching ------------------------------------------------------------------------


def reference_flow_loss(net, obs, act, generator):
    """The lab's specification: z first, then t; velocity a - z at I_t = t a + (1 - t) z."""
    z = torch.randn(act.shape, generator=generator, dtype=act.dtype)
    t = torch.rand(act.shape[0], generator=generator, dtype=act.dtype)
    t_ = t.view(-1, *([1] * (act.dim() - 1)))
    return _sq(net(obs, t_ * act + (1 - t_) * z, t), act - z)


@torch.no_grad()
def reference_flow_sample(net, obs, act_shape, nfe, generator):
    """z = randn((B, *act_shape)); nfe Euler steps of size 1/nfe at times k/nfe."""
    a = torch.randn((obs.shape[0], *act_shape), generator=generator, dtype=obs.dtype)
    for k in range(nfe):
        a = a + _pi(net, obs, a, k / nfe) / nfe
    return a


def check_flow_loss(student_loss) -> None:
    """``student_loss(net, obs, act, generator)``: flow matching with L2, z drawn first
    (``torch.randn(act.shape, generator=generator)``), then t (``torch.rand(B, generator=...)``)."""
    for seed, shape in ((0, (3,)), (1, (4, 2))):
        net, obs, act = _setup(seed, shape)
        want = reference_flow_loss(net, obs, act, torch.Generator().manual_seed(seed))
        got = call_without(
            student_loss,
            LAB,
            net,
            obs,
            act,
            torch.Generator().manual_seed(seed),
            what="my_flow_loss",
        )
        assert torch.is_tensor(got) and got.dim() == 0, "return a scalar tensor"
        gen = torch.Generator().manual_seed(seed)
        z = torch.randn(act.shape, generator=gen)
        t = torch.rand(act.shape[0], generator=gen).view(-1, *([1] * (act.dim() - 1)))
        wrong_sign = _sq(net(obs, t * act + (1 - t) * z, t.flatten()), z - act)
        if torch.allclose(got, wrong_sign, rtol=1e-4):
            raise AssertionError("the velocity of I_t = t a + (1 - t) z is a - z, not z - a")
        assert torch.allclose(got, want, rtol=1e-4), (
            f"loss {got.item():.5f} != {want.item():.5f} (shape {shape}); draw z, then t, build "
            "I_t = t a + (1 - t) z and regress the velocity a - z with a summed squared error"
        )
        assert got.requires_grad, "the loss must be differentiable"


def check_flow_sample(student_sample) -> None:
    """``student_sample(net, obs, act_shape, nfe, generator)``: z = randn((B, *act_shape),
    generator=generator), then ``nfe`` Euler steps of size 1/nfe at t = 0, 1/nfe, ..."""
    for seed, shape, nfe in ((0, (3,), 1), (1, (4, 2), 3), (2, (3,), 9)):
        net, obs, _ = _setup(seed, shape)
        want = reference_flow_sample(net, obs, shape, nfe, torch.Generator().manual_seed(seed))
        got = call_without(
            student_sample, LAB, net, obs, shape, nfe, torch.Generator().manual_seed(seed),
            what="my_flow_sample",
        )  # fmt: skip
        assert got.shape == want.shape, f"shape {tuple(got.shape)} != {tuple(want.shape)}"
        assert torch.allclose(got, want, atol=1e-5), (
            f"wrong result for nfe={nfe}: a_(k+1) = a_k + h b(o, a_k, t_k) with h = 1/nfe and "
            "t_k = k h (the field is evaluated at the start of each step)"
        )


def mode_fractions(samples: torch.Tensor) -> tuple[float, float]:
    """(fraction of samples near +1, fraction between the modes |a| < 0.5)."""
    return (samples > 0.5).float().mean().item(), (samples.abs() < 0.5).float().mean().item()


def check_flow_lab(student_loss, student_sample, steps: int = 1500, tol: float = 0.08) -> None:
    """Train a flow on the bimodal toy with ``student_loss``, sample it with ``student_sample``
    (9 Euler steps) and compare the fraction of samples in the +1 mode with p(o) at o = -0.6,
    0, 0.6; fewer than 10% of the samples may lie between the modes."""
    check_flow_loss(student_loss)
    check_flow_sample(student_sample)
    grade_trained_flow(student_loss, student_sample, steps, tol)


def grade_trained_flow(student_loss, student_sample, steps: int = 1500, tol: float = 0.08):
    """The training half of ``check_flow_lab``: mode fractions of the trained toy."""
    net = call_without(_train, LAB, student_loss, steps, what="training with my_flow_loss")
    o = torch.tensor(PROBE)[:, None].repeat_interleave(2000, 0)
    samples = call_without(
        student_sample,
        LAB,
        net,
        o,
        (1,),
        9,
        torch.Generator().manual_seed(1),
        what="my_flow_sample",
    ).view(len(PROBE), -1)
    for row, oi in zip(samples, PROBE, strict=True):
        p = (1 + 0.7 * oi) / 2
        plus, between = mode_fractions(row)
        assert between < 0.1, (
            f"at o = {oi}: {between:.0%} of the samples lie between the modes (|a| < 0.5); a "
            "trained flow sends almost all of them to -1 or +1"
        )
        assert abs(plus - p) < tol, (
            f"at o = {oi}: {plus:.2f} of the samples near +1, the expert's p(+1|o) is {p:.2f}"
        )


# --- MIP ----------------------------------------------------------------------------------


def check_mip_loss(student_loss) -> None:
    """``student_loss(net, obs, act, generator)``: Eq. (mip_training) with L2, one draw
    ``z = torch.randn(act.shape, generator=generator)``; equal weights on the two terms."""
    for seed, shape in ((0, (3,)), (1, (4, 2))):
        net, obs, act = _setup(seed, shape)
        want = (
            objectives.get("mip")
            .loss(net, obs, act, generator=torch.Generator().manual_seed(seed))
            .mean()
        )  # the batch mean of the library's per-sample losses
        first_only = objectives.get("regression").loss(net, obs, act).mean()
        got = call_without(
            student_loss,
            LAB,
            net,
            obs,
            act,
            torch.Generator().manual_seed(seed),
            what="my_mip_loss",
        )
        assert torch.is_tensor(got) and got.dim() == 0, "return a scalar tensor"
        if torch.allclose(got, first_only, rtol=1e-4):
            raise AssertionError("only the first term: add the denoising term at t* = 0.9")
        assert torch.allclose(got, want, rtol=1e-4), (
            f"loss {got.item():.5f} != {want.item():.5f} (shape {shape}); check the interpolant "
            "t* a + (1 - t*) z and that both terms target a"
        )
        assert got.requires_grad, "the loss must be differentiable"


def check_mip_sample(student_sample) -> None:
    """``student_sample(net, obs, act_shape)``: MIP's inference, Eq. (pimip_inference)."""
    for seed, shape in ((0, (3,)), (1, (4, 2))):
        net, obs, _ = _setup(seed, shape)
        mip = objectives.get("mip")
        want = mip.sample(net, obs, shape)
        unscaled = _pi(net, obs, mip.sample(net, obs, shape, nfe=1), T_STAR)
        got = call_without(student_sample, LAB, net, obs, shape, what="my_mip_sample")
        assert got.shape == want.shape, f"shape {tuple(got.shape)} != {tuple(want.shape)}"
        if torch.allclose(got, unscaled, atol=1e-5):
            raise AssertionError(
                "feed t* * a0_hat to the second pass, not a0_hat (Eq. pimip_inference)"
            )
        assert torch.allclose(got, want, atol=1e-5), "not pi(o, t* pi(o, 0, 0), t*)"


def check_mip_lab(student_loss, student_sample, steps: int = 600) -> None:
    """Train MIP on the bimodal toy twice, with ``student_loss`` and with the library's loss
    (same seed, same data), and read each out: the student's sampler on the student's network
    must match the library's sampler on the library's network, and snap to the majority mode."""
    check_mip_loss(student_loss)
    check_mip_sample(student_sample)
    grade_trained_mip(student_loss, student_sample, steps)


def grade_trained_mip(student_loss, student_sample, steps: int = 600) -> None:
    """The training half of ``check_mip_lab``: the trained toy against the library's."""
    mip = objectives.get("mip")
    reference = _train(lambda net, obs, act, g: mip.loss(net, obs, act, generator=g).mean(), steps)
    o = torch.tensor(PROBE)[:, None]
    want = mip.sample(reference, o, 1)
    net = call_without(_train, LAB, student_loss, steps, what="training with my_mip_loss")
    got = call_without(student_sample, LAB, net, o, (1,), what="my_mip_sample")
    assert torch.allclose(got, want, atol=0.05), (
        f"trained with your loss and read out with your sampler, MIP gives {got[:, 0].tolist()} "
        f"at o = {list(PROBE)}; the library gives {want[:, 0].tolist()}"
    )
    assert got[-1, 0] > 0.6 and got[0, 0] < -0.6, (
        "MIP's second pass should snap to the majority mode at o = +-0.6"
    )


# --- straight flow ------------------------------------------------------------------------


def check_sf_integrator(student_integrate) -> None:
    """``student_integrate(net, obs, z, nfe)``: the appendix's straight-flow integrator from
    a_0 = z on the grid s_k = k / nfe, the network fed ``s * a_s`` at time 0."""
    sf = objectives.get("straight_flow")
    # nfe = 1 is the one-call rule pi(o, z, 0) in the library, not the integrator: start at 2.
    for seed, nfe in ((0, 2), (1, 3), (2, 9)):
        net, obs, act = _setup(seed)
        z = torch.randn(act.shape, generator=torch.Generator().manual_seed(seed))
        want = sf.sample(
            net, obs, 3, nfe=nfe, noise="gaussian", generator=torch.Generator().manual_seed(seed)
        )
        got = call_without(student_integrate, LAB, net, obs, z, nfe, what="my_sf_integrate")
        assert got.shape == want.shape, f"shape {tuple(got.shape)} != {tuple(want.shape)}"
        assert torch.allclose(got, want, atol=1e-5), f"wrong result for nfe={nfe}"
