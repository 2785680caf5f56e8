"""Checks for the coursework of ``tutorial/01_objectives.ipynb``."""

import torch

from toyexp import nets, objectives


def _setup(seed: int, act_shape=(3,)):
    gen = torch.Generator().manual_seed(seed)
    torch.manual_seed(seed)
    net = nets.ConditionalMLP(2, act_shape, hidden=16, depth=1)
    return net, torch.randn(8, 2, generator=gen), torch.randn(8, *act_shape, generator=gen)


def check_mip_loss(student_loss) -> None:
    """``student_loss(net, obs, act, generator)``: Eq. (mip_training) with L2, one draw
    ``z = torch.randn(act.shape, generator=generator)``; equal weights on the two terms."""
    for seed, shape in ((0, (3,)), (1, (4, 2))):
        net, obs, act = _setup(seed, shape)
        got = student_loss(net, obs, act, torch.Generator().manual_seed(seed))
        want = objectives.get("mip").loss(
            net, obs, act, generator=torch.Generator().manual_seed(seed)
        )
        assert torch.is_tensor(got) and got.dim() == 0, "return a scalar tensor"
        first_only = objectives.get("regression").loss(net, obs, act)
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
        got = student_sample(net, obs, shape)
        want = objectives.get("mip").sample(net, obs, shape)
        assert got.shape == want.shape, f"shape {tuple(got.shape)} != {tuple(want.shape)}"
        unscaled = net(
            obs, objectives.get("mip").sample(net, obs, shape, nfe=1), torch.full((8,), 0.9)
        )
        if torch.allclose(got, unscaled, atol=1e-5):
            raise AssertionError(
                "feed t* * a0_hat to the second pass, not a0_hat (Eq. pimip_inference)"
            )
        assert torch.allclose(got, want, atol=1e-5), "not pi(o, t* pi(o, 0, 0), t*)"


def check_sf_integrator(student_integrate) -> None:
    """``student_integrate(net, obs, z, nfe)``: the appendix's straight-flow integrator from
    a_0 = z on the grid s_k = k / nfe, the network fed ``s * a_s`` at time 0."""
    sf = objectives.get("straight_flow")
    # nfe = 1 is the one-call rule pi(o, z, 0) in the library, not the integrator: start at 2.
    for seed, nfe in ((0, 2), (1, 3), (2, 9)):
        net, obs, act = _setup(seed)
        z = torch.randn(act.shape, generator=torch.Generator().manual_seed(seed))
        got = student_integrate(net, obs, z, nfe)
        want = sf.sample(
            net, obs, 3, nfe=nfe, noise="gaussian", generator=torch.Generator().manual_seed(seed)
        )
        assert got.shape == want.shape, f"shape {tuple(got.shape)} != {tuple(want.shape)}"
        assert torch.allclose(got, want, atol=1e-5), f"wrong result for nfe={nfe}"
