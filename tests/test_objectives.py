"""Every objective's loss equals its printed equation, and the shared interface behaves as declared.

The equation tests use a probe network whose output is a known affine function of its inputs,
replay the objective's documented noise draws from a generator with the same seed, and write
each equation out literally. They compare the loss value and its gradient: the gradient catches
a misplaced (or missing) stop-gradient, which leaves the value unchanged. For the flow-map
objectives (CTM, LMD, MeanFlow) the probe's Jacobian-vector products are written out by hand, so
the check also covers which time each derivative is taken in.
"""

import importlib
import sys
import textwrap

import numpy as np
import pytest
import torch
from torch import nn

from toyexp.gcp import batched, nets, objectives, train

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
# The paper's ten and the few-step shortcut objectives (loaded by name, see objectives.get).
ALL = objectives.OBJECTIVES | {name: objectives.get(name) for name in objectives.SHORTCUTS}


def obs_dim(module, base: int) -> int:
    """The observation width the objective's network needs for a task of width ``base``."""
    return base + objectives.declared(module, "OBS_EXTRA")


class ProbeNet(nn.Module):
    """net(obs, x, t) = w * x + u * sum(obs) + v * t + b, elementwise over the action shape."""

    def __init__(self, act_shape: tuple[int, ...], seed: int = 123) -> None:
        super().__init__()
        gen = torch.Generator().manual_seed(seed)
        self.w, self.u, self.v, self.b = (
            nn.Parameter(torch.randn(act_shape, generator=gen)) for _ in range(4)
        )

    def forward(self, obs, x, t):
        s = obs.sum(dim=1).view(-1, *([1] * (x.dim() - 1)))
        return self.w * x + self.u * s + self.v * t.view_as(s) + self.b


def err(pred, target, norm):
    """The per-sample error ``(B,)``, summed over the action dimensions."""
    d = pred - target
    return (d.abs() if norm == "l1" else d**2).flatten(1).sum(1)


def fit(objective, net, obs, act, *, seed, progress=False, **kwargs):
    """``train.fit`` with its ``OptimConfig`` fields given as keywords beside the objective's."""
    names = train.OptimConfig.__dataclass_fields__
    config = train.OptimConfig(**{k: v for k, v in kwargs.items() if k in names})
    hparams = {k: v for k, v in kwargs.items() if k not in names}
    return train.fit(objective, net, (obs, act), config, seed=seed, progress=progress, **hparams)


def pi(net, obs, x, t):
    return net(obs, x, torch.full((obs.shape[0],), float(t)))


def packed(net, obs, x, time, gap):
    """The flow map's network call: the gap t - s as an extra observation column."""
    return net(torch.cat([obs, gap[:, None]], dim=1), x, time)


def col(t, act):
    return t.view(-1, *([1] * (act.dim() - 1)))


def shortcut_loss(name, net, obs, act, g, norm, teacher):
    """CTM, LMD and MeanFlow as their docstrings write them, with the probe's derivatives by hand:
    d/dt of net([o, t - s], x, s) is u (the gap's coefficient); d/ds of net([o, t - s], x, t)
    along (a - z, 1, 0) is w (a - z) - u."""
    z = torch.randn(act.shape, generator=g)
    pair = torch.rand((2, act.shape[0]), generator=g)
    s, t = pair.min(dim=0).values, pair.max(dim=0).values
    x = col(s, act) * act + (1 - col(s, act)) * z
    if name == "meanflow":
        t = torch.where(torch.rand(s.shape, generator=g) < 0.75, s, t)
        u = packed(net, obs, x, t, t - s)
        du_ds = net.w * (act - z) - net.u
        return err(u, (act - z + col(t - s, act) * du_ds).detach(), norm)
    x_t = x + col(t - s, act) * packed(net, obs, x, s, t - s)
    if name == "lmd":
        dx_dt = packed(net, obs, x, s, t - s) + col(t - s, act) * net.u
        return err(dx_dt, teacher(obs, x_t, t), norm)
    assert name == "ctm", name
    mid = s + torch.rand(s.shape, generator=g) * (t - s)
    y, h = x, (mid - s) / 4
    for k in range(4):  # the teacher's Euler steps from s to the intermediate time
        y = y + col(h, act) * teacher(obs, y, s + k * h)
    target = (y + col(t - mid, act) * packed(net, obs, y, mid, t - mid)).detach()
    dsm = err(packed(net, obs, x, s, torch.zeros_like(s)), act - z, norm)
    return err(x_t, target, norm) + dsm


def expected_loss(name, variant, net, obs, act, seed, norm, teacher=None):
    """The paper's equations, written out independently of toyexp.gcp.objectives."""
    g = torch.Generator().manual_seed(seed)
    if name in objectives.SHORTCUTS:
        return shortcut_loss(name, net, obs, act, g, norm, teacher)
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
    for name, module in ALL.items()
    for variant in getattr(module, "VARIANTS", (None,))
]


def teacher_kwargs(module, act_shape, device="cpu"):
    """``{"teacher": probe}`` for an objective that distils a trained network, else ``{}``."""
    if objectives.declared(module, "TEACHER") is None:
        return {}
    return {"teacher": ProbeNet(act_shape, seed=321).to(device).requires_grad_(False)}


@pytest.mark.parametrize("norm", ["l2", "l1"])
@pytest.mark.parametrize("act_shape", [(3,), (4, 2)])
@pytest.mark.parametrize(("name", "variant"), CASES)
def test_loss_equals_equation(name, variant, act_shape, norm):
    gen = torch.Generator().manual_seed(7)
    obs = torch.randn(6, 2, generator=gen)
    act = torch.randn(6, *act_shape, generator=gen)
    kwargs = {} if variant is None else {"variant": variant}
    teacher = teacher_kwargs(ALL[name], act_shape)
    net = ProbeNet(act_shape)
    got = objectives.get(name).loss(
        net, obs, act, generator=torch.Generator().manual_seed(5), norm=norm, **kwargs, **teacher
    )
    got_grads = torch.autograd.grad(got.mean(), list(net.parameters()))
    want = expected_loss(name, variant or "main", net, obs, act, 5, norm, **teacher)
    if variant is None and name == "mip_nosup":  # default variant is "printed"
        want = expected_loss(name, "printed", net, obs, act, 5, norm)
    want_grads = torch.autograd.grad(want.mean(), list(net.parameters()))
    # Same operations in the same order up to float32 reassociation.
    torch.testing.assert_close(got, want, rtol=1e-5, atol=1e-6)
    for a, b in zip(got_grads, want_grads, strict=True):
        torch.testing.assert_close(a, b, rtol=1e-5, atol=1e-6)


@pytest.mark.parametrize("time_sampling", ["logit_normal", "beta"])
def test_flow_time_sampling_laws(time_sampling):
    """The recipe's alternative laws of t: the loss with t written out by hand, and the law's
    shape (logit-normal: median 1/2; Beta(1.5, 1) mirrored: mean 0.999 (1 - 3/5) = 0.3996)."""
    net = ProbeNet((4, 2))
    obs, act = torch.randn(6, 2), torch.randn(6, 4, 2)
    g = torch.Generator().manual_seed(5)
    z = torch.randn(act.shape, generator=g)
    if time_sampling == "logit_normal":
        t = torch.sigmoid(torch.randn(6, generator=g))
    else:
        t = 0.999 * (1 - torch.rand(6, generator=g) ** (2 / 3))
    t_ = t.view(-1, 1, 1)
    expected = err(net(obs, t_ * act + (1 - t_) * z, t), act - z, "l2")
    flow = objectives.get("flow")
    g = torch.Generator().manual_seed(5)
    got = flow.loss(net, obs, act, generator=g, time_sampling=time_sampling)
    torch.testing.assert_close(got, expected)
    draws = flow.sample_time(20_000, time_sampling, torch.Generator().manual_seed(1), obs)
    assert 0 <= draws.min() and draws.max() <= 1
    # 20k draws: the standard error of the median / mean is ~0.002, so 0.01 is 5 of them.
    centre = draws.median() if time_sampling == "logit_normal" else draws.mean()
    assert abs(float(centre) - (0.5 if time_sampling == "logit_normal" else 0.3996)) < 0.01
    with pytest.raises(ValueError, match="valid"):
        flow.loss(net, obs, act, time_sampling="normal")


def test_stop_gradient_matters():
    """The gradient check above can fail: removing a stop-gradient changes the gradient."""
    gen = torch.Generator().manual_seed(0)
    obs, act = torch.randn(6, 2, generator=gen), torch.randn(6, 3, generator=gen)
    net = ProbeNet((3,))

    def grads(variant):
        loss = objectives.get("mip_nosup").loss(
            net, obs, act, generator=torch.Generator().manual_seed(1), variant=variant
        )
        return torch.autograd.grad(loss.mean(), list(net.parameters()))

    printed, end_to_end = grads("printed"), grads("end_to_end")
    assert any(not torch.allclose(a, b) for a, b in zip(printed, end_to_end, strict=True))


@pytest.mark.parametrize("name", ["lmd", "meanflow"])
def test_flow_map_derivatives_match_finite_differences(name):
    """The Jacobian-vector products on a real network (sinusoidal time features, LayerNorm,
    GELU) in float64: each loss equals its equation with the derivative replaced by a central
    difference, d/dt X_{s,t}(I_s) for LMD and d/ds u(I_s + eps (a - z), s + eps, t) for MeanFlow."""
    torch.manual_seed(0)
    net = nets.ConditionalMLP(3, 2, hidden=16, depth=2).double()
    teacher = nets.ConditionalMLP(2, 2, hidden=16, depth=1).double().requires_grad_(False)
    gen = torch.Generator().manual_seed(1)
    obs = torch.randn(8, 2, generator=gen, dtype=torch.float64)
    act = torch.randn(8, 2, generator=gen, dtype=torch.float64)
    g, eps = torch.Generator().manual_seed(2), 1e-5
    z = torch.randn(act.shape, generator=g, dtype=torch.float64)
    pair = torch.rand((2, 8), generator=g, dtype=torch.float64)
    s, t = pair.min(dim=0).values, pair.max(dim=0).values
    x = s[:, None] * act + (1 - s[:, None]) * z
    with torch.no_grad():
        if name == "lmd":

            def x_at(t):
                return x + (t - s)[:, None] * packed(net, obs, x, s, t - s)

            deriv = (x_at(t + eps) - x_at(t - eps)) / (2 * eps)
            want = err(deriv, teacher(obs, x_at(t), t), "l2")
            kwargs = {"teacher": teacher}
        else:
            t = torch.where(torch.rand(8, generator=g, dtype=torch.float64) < 0.75, s, t)
            v = act - z

            def u_at(e):
                return packed(net, obs, x + e * v, t, t - (s + e))

            deriv = (u_at(eps) - u_at(-eps)) / (2 * eps)
            want = err(u_at(0.0), v + (t - s)[:, None] * deriv, "l2")
            kwargs = {}
        got = objectives.get(name).loss(
            net, obs, act, generator=torch.Generator().manual_seed(2), **kwargs
        )
    torch.testing.assert_close(got, want, rtol=1e-6, atol=1e-8)


@pytest.mark.parametrize("name", ["ctm", "lmd"])
def test_distillation_needs_a_teacher(name):
    net = ProbeNet((3,))
    with pytest.raises(ValueError, match="teacher="):
        objectives.get(name).loss(net, torch.zeros(4, 2), torch.zeros(4, 3))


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
    # The shortcut objectives: loaded by name from their files, kept apart from the ten.
    for name in objectives.SHORTCUTS:
        module = objectives.get(name)
        assert module.NAME == name and objectives.LOADED[name] is module
        assert name not in objectives.OBJECTIVES and objectives.get(name) is module
        assert list(module.COMPONENTS) == list(objectives.COMPONENT_KEYS)
        assert tuple(module.COMPONENTS.values()) == (T, T, F)
        assert module.OBS_EXTRA == 1
    assert [getattr(ALL[n], "TEACHER", None) for n in objectives.SHORTCUTS] == [
        "flow",
        "flow",
        None,
    ]


@pytest.fixture
def scratch_objectives(tmp_path, monkeypatch):
    """A temporary folder on ``toyexp.gcp.objectives.__path__``; files written there are
    objectives ``toyexp.gcp.objectives.<name>``. Registrations and imported modules are discarded
    afterwards."""
    monkeypatch.setattr(objectives, "__path__", [*objectives.__path__, str(tmp_path)])
    monkeypatch.setattr(objectives, "LOADED", {})
    monkeypatch.syspath_prepend(str(tmp_path))

    def write(relative: str, text: str) -> None:
        path = tmp_path / relative
        path.parent.mkdir(parents=True, exist_ok=True)
        path.write_text(textwrap.dedent(text))
        importlib.invalidate_caches()

    yield write
    for key in [
        k for k, m in sys.modules.items() if str(tmp_path) in str(getattr(m, "__file__", ""))
    ]:
        del sys.modules[key]


HALVED = """
    \"\"\"A throwaway objective: regress onto scale * a from a zero input, sample / scale.\"\"\"

    import torch

    from ._common import action_shape, at_time, check_batch, choose, error

    NAME = "halved"
    COMPONENTS = {"distributional": False, "stochasticity": False, "supervised_iteration": False}
    DEFAULT_NFE = 1
    VALID_NFE = (1,)
    NOISE_MODES = ("zero",)
    DEFAULT_NOISE = "zero"


    def loss(net, obs, act, *, generator=None, norm="l2", scale=0.5):
        check_batch(obs, act)
        return error(at_time(net, obs, torch.zeros_like(act), 0.0), scale * act, norm)


    @torch.no_grad()
    def sample(net, obs, act_shape, *, nfe=None, noise=None, generator=None, scale=0.5):
        choose(NAME, "nfe", nfe, DEFAULT_NFE, VALID_NFE)
        shape = (obs.shape[0], *action_shape(act_shape))
        return at_time(net, obs, torch.zeros(shape, device=obs.device), 0.0) / scale
"""


def test_a_new_file_is_an_objective_by_name(scratch_objectives):
    """One file in the objectives folder is enough: ``fit`` and ``get`` find it by name."""
    scratch_objectives("halved.py", HALVED)
    obs, act = torch.rand(64, 2), torch.full((64, 1), 2.0)
    torch.manual_seed(0)
    net = nets.ConditionalMLP(2, 1, hidden=16, depth=1)
    kwargs = {"steps": 300, "batch_size": 64, "lr": 1e-2, "seed": 0, "progress": False}
    history = fit("halved", net, obs, act, **kwargs, scale=0.25)  # scale: to its loss
    module = objectives.get("halved")
    assert (
        module.__name__ == "toyexp.gcp.objectives.halved" and objectives.LOADED["halved"] is module
    )
    assert history[-1] < 1e-2 < history[0]
    # Trained to a / 4 = 0.5; the file's own sampler undoes its scale.
    out = module.sample(net, obs[:5], 1, scale=0.25)
    torch.testing.assert_close(out, torch.full((5, 1), 2.0), rtol=0, atol=0.05)
    assert "halved" in objectives.names()
    with pytest.raises(ValueError, match="valid: regression, flow, .*halved"):
        objectives.get("halve")


def test_bad_objective_files_say_what_is_wrong(scratch_objectives):
    no_sampler = HALVED.replace("def sample", "def draw").replace('"halved"', '"no_sampler"')
    scratch_objectives("no_sampler.py", no_sampler)
    with pytest.raises(ValueError, match="not an objective: it lacks sample"):
        objectives.get("no_sampler")
    scratch_objectives("copied.py", HALVED)
    with pytest.raises(ValueError, match="declares NAME = 'halved'"):
        objectives.get("copied")
    # An import error inside the file is the file's, not an unknown name: it propagates.
    scratch_objectives("broken.py", "import a_module_that_is_not_installed\n")
    with pytest.raises(ModuleNotFoundError, match="a_module_that_is_not_installed"):
        objectives.get("broken")
    assert not objectives.LOADED
    # A dotted path names a module anywhere on sys.path.
    scratch_objectives("lab/__init__.py", "")
    scratch_objectives(
        "lab/mine.py", HALVED.replace("from ._common", "from toyexp.gcp.objectives._common")
    )
    assert objectives.get("lab.mine").NAME == "halved"
    with pytest.raises(ValueError, match="unknown objective 'lab.theirs'"):
        objectives.get("lab.theirs")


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
    for name in objectives.SHORTCUTS:  # two jumps by default, any number valid
        module = objectives.get(name)
        assert module.DEFAULT_NFE == 2 and 1 in module.VALID_NFE and 1000 in module.VALID_NFE
        assert 0 not in module.VALID_NFE and 1.5 not in module.VALID_NFE


@pytest.mark.parametrize("name", list(ALL))
@pytest.mark.parametrize("act_shape", [3, (4, 2)])
def test_trains_and_samples_every_declared_mode(name, act_shape):
    module = objectives.get(name)
    gen = torch.Generator().manual_seed(0)
    shape = (act_shape,) if isinstance(act_shape, int) else act_shape
    obs, act = torch.randn(32, 5, generator=gen), torch.randn(32, *shape, generator=gen)
    torch.manual_seed(0)
    net = nets.ConditionalMLP(obs_dim(module, 5), act_shape, hidden=16, depth=1)
    teacher = {}  # an untrained flow network stands in for a trained teacher
    if objectives.declared(module, "TEACHER"):
        teacher = {"teacher": nets.ConditionalMLP(5, act_shape, hidden=16, depth=1)}
    history = fit(
        name, net, obs, act, steps=3, batch_size=8, lr=1e-3, seed=0, progress=False, **teacher
    )
    assert len(history) == 3 and all(torch.isfinite(torch.tensor(history)))
    open_ended = 1000 in module.VALID_NFE
    nfes = (1, 3) if open_ended else tuple(module.VALID_NFE)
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
    if not open_ended:
        with pytest.raises(ValueError, match="invalid nfe"):
            module.sample(net, obs[:4], act_shape, nfe=3)


def test_deterministic_objectives_ignore_the_generator():
    """T4: MIP, RR and the MIP variants use no noise at inference; flow, TSD and the shortcut
    policies do."""
    gen = torch.Generator().manual_seed(0)
    obs = torch.randn(8, 2, generator=gen)
    for name, module in ALL.items():
        torch.manual_seed(0)
        net = nets.ConditionalMLP(obs_dim(module, 2), 3, hidden=16, depth=1)
        a = module.sample(net, obs, 3, generator=torch.Generator().manual_seed(1))
        b = module.sample(net, obs, 3, generator=torch.Generator().manual_seed(2))
        assert torch.equal(a, b) == (module.DEFAULT_NOISE == "zero"), name


def test_same_seed_same_history_and_other_seed_differs():
    gen = torch.Generator().manual_seed(0)
    obs, act = torch.randn(64, 3, generator=gen), torch.randn(64, 2, generator=gen)

    def run(seed, ema=None):
        torch.manual_seed(0)
        net = nets.ConditionalMLP(3, 2, hidden=16, depth=1)
        hist = fit(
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
    """With ema=d, the final weights equal the recursion avg <- d avg + (1 - d) param.

    d = 0.9, not 0.5: at 0.5 the decay and 1 - d coincide, and a swapped update would pass.
    """
    decay = 0.9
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
        loss = objectives.get("regression").loss(reference, obs, act).mean()
        opt.zero_grad()
        loss.backward()
        opt.step()
        for a, p in zip(avg, reference.parameters(), strict=True):
            a.mul_(decay).add_((1 - decay) * p.detach())
    fit(
        "regression",
        net,
        obs,
        act,
        steps=5,
        batch_size=16,
        lr=1e-2,
        seed=3,
        ema=decay,
        progress=False,
    )
    for a, p in zip(avg, net.parameters(), strict=True):
        torch.testing.assert_close(p.detach(), a)  # float32 defaults: rounding of the batch mean
    # The average lags the trained weights: the comparison above is not against the raw weights.
    assert any(
        not torch.allclose(a, p.detach()) for a, p in zip(avg, reference.parameters(), strict=True)
    )


def test_lr_schedules_set_every_step_size(monkeypatch):
    """The learning rate of every Adam step: constant, cosine, and linear with warm-up."""
    obs, act = torch.randn(32, 2), torch.randn(32, 3)
    rates = []
    adam_step = torch.optim.Adam.step

    def recording_step(self, *args, **kwargs):
        rates.append(self.param_groups[0]["lr"])
        return adam_step(self, *args, **kwargs)

    monkeypatch.setattr(torch.optim.Adam, "step", recording_step)
    settings = (
        {"lr_schedule": "constant"},
        {"lr_schedule": "cosine"},
        {"lr_schedule": "linear", "warmup": 0.2, "lr_final": 0.1},
    )
    for kwargs in settings:
        net = nets.ConditionalMLP(2, 3, hidden=8, depth=1)
        fit(
            "regression",
            net,
            obs,
            act,
            steps=50,
            batch_size=8,
            lr=1e-2,
            seed=0,
            progress=False,
            **kwargs,
        )
    constant, cosine, linear = np.array(rates[:50]), np.array(rates[50:100]), np.array(rates[100:])
    step = np.arange(50)
    np.testing.assert_allclose(constant, 1e-2)
    np.testing.assert_allclose(cosine, 1e-2 * (1 + np.cos(np.pi * step / 50)) / 2)
    # 10 warm-up steps at 1/10 .. 10/10 of the peak, then linear from 1 towards 0.1 over 40.
    expected = np.where(step < 10, (step + 1) / 10, 0.1 + 0.9 * (1 - (step - 10) / 40))
    np.testing.assert_allclose(linear, 1e-2 * expected)
    with pytest.raises(ValueError, match="valid: constant, cosine, linear"):
        fit(
            "regression",
            net,
            obs,
            act,
            steps=1,
            batch_size=8,
            lr=1e-3,
            seed=0,
            lr_schedule="step",
        )


def test_bf16_precision_runs_the_loss_in_bfloat16_and_keeps_float32_weights():
    """precision="bf16": the network's matmuls see bfloat16 inside the loss, the weights stay
    float32, the run is deterministic per seed and close to the float32 one."""
    gen = torch.Generator().manual_seed(0)
    obs, act = torch.randn(64, 2, generator=gen), torch.randn(64, 3, generator=gen)

    def run(precision):
        torch.manual_seed(0)
        net = nets.ConditionalMLP(2, 3, hidden=16, depth=1)
        dtypes = []
        # fit trains a stack of one (toyexp.gcp.batched)
        linear = (nn.Linear, batched.StackedLinear)
        hook = nn.modules.module.register_module_forward_hook(
            lambda m, i, o: dtypes.append(o.dtype) if isinstance(m, linear) else None
        )
        try:
            history = fit(
                "flow", net, obs, act, steps=20, batch_size=16, lr=1e-3, seed=0,
                precision=precision, progress=False,
            )  # fmt: skip
        finally:
            hook.remove()
        return history, set(dtypes), net

    h32, d32, n32 = run("fp32")
    h16, d16, n16 = run("bf16")
    assert d32 == {torch.float32} and d16 == {torch.bfloat16}
    assert all(p.dtype == torch.float32 for p in n16.parameters())
    assert h16 == run("bf16")[0]
    assert h16 != h32
    # bfloat16 keeps 8 mantissa bits (relative rounding 2**-8 = 0.4% per operation): the first
    # loss, before the weights drift apart, agrees to a few per cent.
    assert h16[0] == pytest.approx(h32[0], rel=0.05)
    with pytest.raises(ValueError, match="valid: fp32, bf16"):
        fit("flow", n16, obs, act, steps=1, batch_size=8, lr=1e-3, seed=0, precision="fp16")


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
        fit("mip", net, obs, torch.zeros(3, 3), steps=1, batch_size=2, lr=1e-3, seed=0)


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


@pytest.mark.parametrize("name", ALL)
def test_objectives_create_tensors_on_the_networks_device(name):
    """Every tensor an objective makes follows its inputs' device: run each loss and sampler on
    PyTorch's ``meta`` device, where mixing in a CPU tensor of more than 0 dimensions raises."""
    module = objectives.get(name)
    net = ProbeNet((4, 2)).to("meta")
    obs, act = torch.empty(5, 3, device="meta"), torch.empty(5, 4, 2, device="meta")
    variants = getattr(module, "VARIANTS", (None,))
    teacher = teacher_kwargs(module, (4, 2), device="meta")
    for variant in variants:
        kwargs = {} if variant is None else {"variant": variant}
        assert module.loss(net, obs, act, **kwargs, **teacher).device.type == "meta"
        for noise in module.NOISE_MODES:
            out = module.sample(net, obs, (4, 2), noise=noise, **kwargs)
            assert out.device.type == "meta" and out.shape == (5, 4, 2)
