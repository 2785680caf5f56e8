"""Every objective's loss equals its printed equation, and the shared interface behaves as declared.

The equation tests use a probe network whose output is a known affine function of its inputs,
replay the objective's documented noise draws from a generator with the same seed, and write
each equation out literally. They compare the loss value and its gradient: the gradient catches
a misplaced (or missing) stop-gradient, which leaves the value unchanged.
"""

import numpy as np
import pytest
import torch
from torch import nn

from toyexp import nets, objectives, train

T_STAR = 0.9
TWO_PASS = (
    "residual_regression",
    "tsd",
    "mip",
    "mip_dagger",
    "mip_nosup",
    "mip_obs",
    "mip_dagger_obs",
)


class ProbeNet(nn.Module):
    """net(obs, x, t) = w * x + u * sum(obs) + v * t + b, elementwise over the action shape."""

    def __init__(self, act_shape: tuple[int, ...]) -> None:
        super().__init__()
        gen = torch.Generator().manual_seed(123)
        self.w, self.u, self.v, self.b = (
            nn.Parameter(torch.randn(act_shape, generator=gen)) for _ in range(4)
        )

    def forward(self, obs, x, t):
        s = obs.sum(dim=1).view(-1, *([1] * (x.dim() - 1)))
        return self.w * x + self.u * s + self.v * t.view_as(s) + self.b


def err(pred, target, norm):
    d = pred - target
    return (d.abs() if norm == "l1" else d**2).flatten(1).sum(1).mean()


def pi(net, obs, x, t):
    return net(obs, x, torch.full((obs.shape[0],), float(t)))


def expected_loss(name, variant, net, obs, act, seed, norm):
    """The paper's equations, written out independently of toyexp.objectives."""
    g = torch.Generator().manual_seed(seed)
    zeros = torch.zeros_like(act)
    ts = T_STAR
    if name == "regression":
        return err(pi(net, obs, zeros, 0), act, norm)
    if name == "flow":
        z = torch.randn(act.shape, generator=g)
        t = torch.rand(act.shape[0], generator=g).view(-1, *([1] * (act.dim() - 1)))
        return err(net(obs, t * act + (1 - t) * z, t.flatten()), act - z, norm)
    if name == "straight_flow":
        z = torch.randn(act.shape, generator=g)
        return err(pi(net, obs, z, 0), act, norm)
    if name == "residual_regression" and variant == "main":
        return err(pi(net, obs, zeros, 0), act, norm) + err(pi(net, obs, ts * act, ts), act, norm)
    if name == "residual_regression":
        p = pi(net, obs, zeros, 0)
        return err(p, ts * act, norm) + err(pi(net, obs, p.detach(), ts), act, norm)
    if name == "tsd" and variant == "main":
        z = torch.randn(act.shape, generator=g)
        i_t = ts * act + (1 - ts) * z
        return err(pi(net, obs, z, 0), i_t / ts, norm) + err(pi(net, obs, i_t, ts), act, norm)
    if name == "tsd":
        z = torch.randn(act.shape, generator=g)
        p = pi(net, obs, z, 0)
        second = pi(net, obs, p.detach() + (1 - ts) * z, ts)
        return err(p, ts * act, norm) + err(second, act, norm)
    if name == "mip":
        z = torch.randn(act.shape, generator=g)
        second = pi(net, obs, ts * act + (1 - ts) * z, ts)
        return err(pi(net, obs, zeros, 0), act, norm) + err(second, act, norm)
    if name == "mip_dagger":
        z = torch.randn(act.shape, generator=g)
        p = pi(net, obs, zeros, 0)
        second = pi(net, obs, ts * p.detach() + (1 - ts) * z, ts)
        return err(p, ts * act, norm) + err(second, act, norm)
    if name == "mip_nosup":
        z = torch.randn(act.shape, generator=g)
        p = pi(net, obs, zeros, 0)
        p = p.detach() if variant == "printed" else p
        return err(pi(net, obs, ts * p + (1 - ts) * z, ts), act, norm)
    if name == "mip_obs":
        z_o = torch.randn(obs.shape, generator=g)
        z = torch.randn(act.shape, generator=g)
        first = pi(net, obs + (1 - ts) * z_o, zeros, 0)
        second = pi(net, obs, ts * act + (1 - ts) * z, ts)
        return err(first, ts * act, norm) + err(second, act, norm)
    if name == "mip_dagger_obs":
        z_o = torch.randn(obs.shape, generator=g)
        z = torch.randn(act.shape, generator=g)
        p = pi(net, obs + (1 - ts) * z_o, zeros, 0)
        second = pi(net, obs, ts * p.detach() + (1 - ts) * z, ts)
        return err(p, ts * act, norm) + err(second, act, norm)
    raise AssertionError(name)


CASES = [
    (name, variant)
    for name, module in objectives.OBJECTIVES.items()
    for variant in getattr(module, "VARIANTS", (None,))
]


@pytest.mark.parametrize("norm", ["l2", "l1"])
@pytest.mark.parametrize("act_shape", [(3,), (4, 2)])
@pytest.mark.parametrize(("name", "variant"), CASES)
def test_loss_equals_equation(name, variant, act_shape, norm):
    gen = torch.Generator().manual_seed(7)
    obs = torch.randn(6, 2, generator=gen)
    act = torch.randn(6, *act_shape, generator=gen)
    kwargs = {} if variant is None else {"variant": variant}
    net = ProbeNet(act_shape)
    got = objectives.get(name).loss(
        net, obs, act, generator=torch.Generator().manual_seed(5), norm=norm, **kwargs
    )
    got_grads = torch.autograd.grad(got, list(net.parameters()))
    want = expected_loss(name, variant or "main", net, obs, act, 5, norm)
    if variant is None and name == "mip_nosup":  # default variant is "printed"
        want = expected_loss(name, "printed", net, obs, act, 5, norm)
    want_grads = torch.autograd.grad(want, list(net.parameters()))
    # Same operations in the same order up to float32 reassociation.
    torch.testing.assert_close(got, want, rtol=1e-5, atol=1e-6)
    for a, b in zip(got_grads, want_grads, strict=True):
        torch.testing.assert_close(a, b, rtol=1e-5, atol=1e-6)


def test_stop_gradient_matters():
    """The gradient check above can fail: removing a stop-gradient changes the gradient."""
    gen = torch.Generator().manual_seed(0)
    obs, act = torch.randn(6, 2, generator=gen), torch.randn(6, 3, generator=gen)
    net = ProbeNet((3,))

    def grads(variant):
        loss = objectives.get("mip_nosup").loss(
            net, obs, act, generator=torch.Generator().manual_seed(1), variant=variant
        )
        return torch.autograd.grad(loss, list(net.parameters()))

    printed, end_to_end = grads("printed"), grads("end_to_end")
    assert any(not torch.allclose(a, b) for a, b in zip(printed, end_to_end, strict=True))


def test_registry_and_components():
    assert set(objectives.OBJECTIVES) == {
        "regression",
        "flow",
        "straight_flow",
        "residual_regression",
        "tsd",
        "mip",
        "mip_dagger",
        "mip_nosup",
        "mip_obs",
        "mip_dagger_obs",
    }
    for name, module in objectives.OBJECTIVES.items():
        assert module.NAME == name and objectives.get(name) is module
        assert objectives.get(module) is module
    flags = {n: tuple(m.COMPONENTS.values()) for n, m in objectives.OBJECTIVES.items()}
    F, T = False, True
    assert flags == {
        "regression": (F, F, F),
        "flow": (T, T, T),
        "straight_flow": (F, T, F),
        "residual_regression": (F, F, T),
        "tsd": (F, T, T),
        "mip": (F, T, T),
        "mip_dagger": (F, T, T),
        "mip_obs": (F, T, T),
        "mip_dagger_obs": (F, T, T),
        "mip_nosup": (F, T, F),
    }
    for module in objectives.OBJECTIVES.values():
        assert list(module.COMPONENTS) == [
            "distributional",
            "stochasticity",
            "supervised_iteration",
        ]
    with pytest.raises(ValueError, match="valid: regression, flow"):
        objectives.get("diffusion")


def test_nfe_defaults_and_validity():
    defaults = {n: m.DEFAULT_NFE for n, m in objectives.OBJECTIVES.items()}
    assert defaults == {"regression": 1, "flow": 9, "straight_flow": 1} | dict.fromkeys(TWO_PASS, 2)
    assert objectives.get("regression").VALID_NFE == (1,)
    for name in ("flow", "straight_flow"):
        valid = objectives.get(name).VALID_NFE
        assert 1 in valid and 9 in valid and 1000 in valid
        assert 0 not in valid and 1.5 not in valid and True not in valid
    for name in TWO_PASS:
        assert tuple(objectives.get(name).VALID_NFE) == (1, 2)


@pytest.mark.parametrize("name", list(objectives.OBJECTIVES))
@pytest.mark.parametrize("act_shape", [3, (4, 2)])
def test_trains_and_samples_every_declared_mode(name, act_shape):
    module = objectives.get(name)
    gen = torch.Generator().manual_seed(0)
    shape = (act_shape,) if isinstance(act_shape, int) else act_shape
    obs, act = torch.randn(32, 5, generator=gen), torch.randn(32, *shape, generator=gen)
    torch.manual_seed(0)
    net = nets.ConditionalMLP(5, act_shape, hidden=16, depth=1)
    history = train.fit(name, net, obs, act, steps=3, batch_size=8, lr=1e-3, seed=0, progress=False)
    assert len(history) == 3 and all(torch.isfinite(torch.tensor(history)))
    nfes = (1, 3) if name in ("flow", "straight_flow") else tuple(module.VALID_NFE)
    assert module.DEFAULT_NOISE in module.NOISE_MODES
    for nfe in nfes:
        for noise in module.NOISE_MODES:
            out = (
                module.sample(
                    net, obs[:4], act_shape, nfe=nfe, noise=noise, generator=gen, n_samples=3
                )
                if noise == "mean"
                else module.sample(net, obs[:4], act_shape, nfe=nfe, noise=noise, generator=gen)
            )
            assert out.shape == (4, *shape) and torch.isfinite(out).all()
    with pytest.raises(ValueError, match="invalid nfe"):
        module.sample(net, obs[:4], act_shape, nfe=0)
    with pytest.raises(ValueError, match="invalid noise"):
        module.sample(net, obs[:4], act_shape, noise="uniform")
    if name not in ("flow", "straight_flow"):
        with pytest.raises(ValueError, match="invalid nfe"):
            module.sample(net, obs[:4], act_shape, nfe=3)


def test_deterministic_objectives_ignore_the_generator():
    """T4: MIP, RR and the MIP variants use no noise at inference; flow and TSD do."""
    gen = torch.Generator().manual_seed(0)
    obs = torch.randn(8, 2, generator=gen)
    torch.manual_seed(0)
    net = nets.ConditionalMLP(2, 3, hidden=16, depth=1)
    for name, module in objectives.OBJECTIVES.items():
        a = module.sample(net, obs, 3, generator=torch.Generator().manual_seed(1))
        b = module.sample(net, obs, 3, generator=torch.Generator().manual_seed(2))
        assert torch.equal(a, b) == (module.DEFAULT_NOISE == "zero"), name


def test_same_seed_same_history_and_other_seed_differs():
    gen = torch.Generator().manual_seed(0)
    obs, act = torch.randn(64, 3, generator=gen), torch.randn(64, 2, generator=gen)

    def run(seed, ema=None):
        torch.manual_seed(0)
        net = nets.ConditionalMLP(3, 2, hidden=16, depth=1)
        hist = train.fit(
            "flow",
            net,
            obs,
            act,
            steps=20,
            batch_size=16,
            lr=1e-3,
            seed=seed,
            ema=ema,
            progress=False,
        )
        return hist, net

    (h1, n1), (h2, n2), (h3, _) = run(0), run(0), run(1)
    assert h1 == h2 and h1 != h3
    assert all(torch.equal(a, b) for a, b in zip(n1.parameters(), n2.parameters(), strict=True))
    _, with_ema = run(0, ema=0.9)
    assert any(
        not torch.equal(a, b) for a, b in zip(n1.parameters(), with_ema.parameters(), strict=True)
    )


def test_ema_weights_are_the_running_average():
    """With ema=d, the final weights equal the recursion avg <- d avg + (1 - d) param."""
    gen = torch.Generator().manual_seed(0)
    obs, act = torch.randn(16, 2, generator=gen), torch.randn(16, 1, generator=gen)
    torch.manual_seed(0)
    net = nets.ConditionalMLP(2, 1, hidden=8, depth=1)
    avg = [p.detach().clone() for p in net.parameters()]
    reference = nets.ConditionalMLP(2, 1, hidden=8, depth=1)
    reference.load_state_dict(net.state_dict())
    # Replay the 5 Adam steps by hand. With batch = N every step sees all the data, so the
    # shuffled order only permutes a batch mean (equal up to float rounding).
    opt = torch.optim.Adam(reference.parameters(), lr=1e-2)
    for _ in range(5):
        loss = objectives.get("regression").loss(reference, obs, act)
        opt.zero_grad()
        loss.backward()
        opt.step()
        for a, p in zip(avg, reference.parameters(), strict=True):
            a.mul_(0.5).add_(0.5 * p.detach())
    train.fit(
        "regression",
        net,
        obs,
        act,
        steps=5,
        batch_size=16,
        lr=1e-2,
        seed=3,
        ema=0.5,
        progress=False,
    )
    for a, p in zip(avg, net.parameters(), strict=True):
        torch.testing.assert_close(p.detach(), a)


def test_cosine_schedule_decays_the_step_size_to_zero(monkeypatch):
    """The learning rate of every Adam step: constant, or lr (1 + cos(pi k / steps)) / 2."""
    obs, act = torch.randn(32, 2), torch.randn(32, 3)
    rates = []
    adam_step = torch.optim.Adam.step

    def recording_step(self, *args, **kwargs):
        rates.append(self.param_groups[0]["lr"])
        return adam_step(self, *args, **kwargs)

    monkeypatch.setattr(torch.optim.Adam, "step", recording_step)
    for schedule in ("constant", "cosine"):
        net = nets.ConditionalMLP(2, 3, hidden=8, depth=1)
        train.fit(
            "regression",
            net,
            obs,
            act,
            steps=50,
            batch_size=8,
            lr=1e-2,
            seed=0,
            progress=False,
            lr_schedule=schedule,
        )
    constant, cosine = np.array(rates[:50]), np.array(rates[50:])
    np.testing.assert_allclose(constant, 1e-2)
    np.testing.assert_allclose(cosine, 1e-2 * (1 + np.cos(np.pi * np.arange(50) / 50)) / 2)
    with pytest.raises(ValueError, match="valid: constant, cosine"):
        train.fit(
            "regression",
            net,
            obs,
            act,
            steps=1,
            batch_size=8,
            lr=1e-3,
            seed=0,
            lr_schedule="linear",
        )


def test_bad_inputs_raise_clear_errors():
    net = nets.ConditionalMLP(2, 3, hidden=8, depth=1)
    obs, act = torch.zeros(4, 2), torch.zeros(4, 3)
    mip = objectives.get("mip")
    with pytest.raises(ValueError, match="same B"):
        mip.loss(net, obs, torch.zeros(5, 3))
    with pytest.raises(ValueError, match=r"obs must be \(B, obs_dim\)"):
        mip.loss(net, torch.zeros(4), act)
    with pytest.raises(ValueError, match=r"obs must be \(B, 2\)"):
        mip.loss(net, torch.zeros(4, 7), act)
    with pytest.raises(ValueError, match="x must be"):
        mip.loss(net, obs, torch.zeros(4, 5))
    with pytest.raises(ValueError, match="valid norms: l1, l2"):
        mip.loss(net, obs, act, norm="huber")
    with pytest.raises(ValueError, match="valid: main, appendix"):
        objectives.get("tsd").loss(net, obs, act, variant="paper")
    with pytest.raises(TypeError):
        mip.loss(net, obs, act, tstar=0.5)  # misspelt hyper-parameter
    with pytest.raises(ValueError, match="valid: film, concat"):
        nets.ConditionalMLP(2, 3, cond="attention")
    with pytest.raises(ValueError, match="equal N"):
        train.fit("mip", net, obs, torch.zeros(3, 3), steps=1, batch_size=2, lr=1e-3, seed=0)


@pytest.mark.parametrize("cond", ["film", "concat"])
def test_network_uses_every_input(cond):
    """The output depends on obs, x and t (a network that ignored t could not be a flow)."""
    torch.manual_seed(0)
    net = nets.ConditionalMLP(3, (4, 2), hidden=16, depth=2, cond=cond)
    gen = torch.Generator().manual_seed(0)
    obs, x = torch.randn(5, 3, generator=gen), torch.randn(5, 4, 2, generator=gen)
    t = torch.rand(5, generator=gen)
    base = net(obs, x, t)
    assert base.shape == (5, 4, 2)
    assert not torch.allclose(base, net(obs + 0.1, x, t))
    assert not torch.allclose(base, net(obs, x + 0.1, t))
    assert not torch.allclose(base, net(obs, x, (t + 0.1) % 1))
