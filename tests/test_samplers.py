"""Every objective's ``sample`` equals the inference rule its docstring writes out.

A probe network whose output is a known function of ``(obs, x, t)`` stands in for a trained one;
each rule is written out here by hand (which input each pass sees, which z, the ``/ t*`` of a
one-pass read-out of a first pass trained to t* a), with the noise replayed from a generator
seeded like the sampler's. Afterwards the two generators must agree on their next draw: the
sampler drew exactly the documented noise, no more and no less.
"""

import pytest
import torch

from toyexp.gcp import objectives

T_STAR = 0.9  # the paper's default
SEED = 11
SHAPES = [(3,), (4, 2)]
TWO_PASS = (
    "residual_regression",
    "tsd",
    "mip",
    "mip_dagger",
    "mip_nosup",
    "mip_obs",
    "mip_dagger_obs",
)


class ProbeNet:
    """net(obs, x, t) = w (1 + t) x + v t^2 + u tanh(obs . k) + b, elementwise over the action.

    The gain on x depends on t and the offset is not linear in t, so a pass run at the wrong
    time, or fed the wrong input, gives a different output; every row of obs gives its own.
    """

    def __init__(self, act_shape, obs_dim=2):
        gen = torch.Generator().manual_seed(123)
        self.w, self.v, self.u, self.b = (torch.randn(act_shape, generator=gen) for _ in range(4))
        self.k = torch.randn(obs_dim, generator=gen)
        self.calls = 0

    def __call__(self, obs, x, t):
        self.calls += 1
        assert t.shape == (obs.shape[0],) and x.shape[0] == obs.shape[0]
        t_ = t.view(-1, *([1] * (x.dim() - 1)))
        s = torch.tanh(obs @ self.k).view_as(t_)
        return self.w * (1 + t_) * x + self.v * t_**2 + self.u * s + self.b


def pi(net, obs, x, t):
    return net(obs, x, torch.full((obs.shape[0],), float(t)))


def setup(act_shape, batch=5):
    obs = torch.randn(batch, 2, generator=torch.Generator().manual_seed(7))
    return ProbeNet(act_shape), obs, (batch, *act_shape)


def assert_same_next_draw(used: torch.Generator, replay: torch.Generator):
    """The sampler consumed exactly as many numbers from ``used`` as the rule from ``replay``."""
    assert torch.equal(torch.randn(8, generator=used), torch.randn(8, generator=replay))


# Same float32 operations as the sampler up to reassociation (9 Euler steps at most).
def assert_close(got, want):
    torch.testing.assert_close(got, want, rtol=1e-5, atol=1e-6)


# ------------------------------------------------------------------------- one-pass samplers
@pytest.mark.parametrize("act_shape", SHAPES)
def test_regression_is_one_call_from_zero(act_shape):
    net, obs, shape = setup(act_shape)
    gen = torch.Generator().manual_seed(SEED)
    got = objectives.get("regression").sample(net, obs, act_shape, generator=gen)
    assert net.calls == 1
    assert_close(got, pi(net, obs, torch.zeros(shape), 0))
    assert_same_next_draw(gen, torch.Generator().manual_seed(SEED))


def euler(net, obs, a, nfe):
    """a_{k+1} = a_k + h b_{hk}(a_k | o) with h = 1 / nfe, written out."""
    h = 1.0 / nfe
    for k in range(nfe):
        a = a + h * pi(net, obs, a, k * h)
    return a


@pytest.mark.parametrize("act_shape", SHAPES)
@pytest.mark.parametrize("noise", ["gaussian", "zero", "mean"])
@pytest.mark.parametrize("nfe", [1, 2, 3, 9])
def test_flow_integrates_the_field_with_euler_steps(nfe, noise, act_shape):
    net, obs, shape = setup(act_shape)
    n_samples = 4
    gen, replay = torch.Generator().manual_seed(SEED), torch.Generator().manual_seed(SEED)
    got = objectives.get("flow").sample(
        net, obs, act_shape, nfe=nfe, noise=noise, generator=gen, n_samples=n_samples
    )
    if noise == "zero":
        want = euler(net, obs, torch.zeros(shape), nfe)
    elif noise == "gaussian":
        want = euler(net, obs, torch.randn(shape, generator=replay), nfe)
    else:  # draw j of observation b is z[b, j]; the mean action averages the n integrated draws
        z = torch.randn((shape[0], n_samples, *shape[1:]), generator=replay)
        want = torch.stack([euler(net, obs, z[:, j], nfe) for j in range(n_samples)]).mean(0)
    assert_close(got, want)
    assert_same_next_draw(gen, replay)


def straight_flow_rule(net, obs, z, nfe, interpolant_input):
    """nfe = 1: pi(o, z, 0); else the appendix integrator on s_k = k / nfe from a_0 = z."""
    if nfe == 1:
        return pi(net, obs, z, 0)
    a = z
    for k in range(nfe):
        s, t = k / nfe, (k + 1) / nfe
        x = a if interpolant_input else s * a
        a = ((t - s) / (1 - s)) * pi(net, obs, x, 0) + ((1 - t) / (1 - s)) * a
    return a


@pytest.mark.parametrize("act_shape", SHAPES)
@pytest.mark.parametrize("interpolant_input", [False, True])
@pytest.mark.parametrize("noise", ["zero", "gaussian"])
@pytest.mark.parametrize("nfe", [1, 2, 3, 5])
def test_straight_flow_follows_the_appendix_integrator(nfe, noise, interpolant_input, act_shape):
    net, obs, shape = setup(act_shape)
    gen, replay = torch.Generator().manual_seed(SEED), torch.Generator().manual_seed(SEED)
    got = objectives.get("straight_flow").sample(
        net,
        obs,
        act_shape,
        nfe=nfe,
        noise=noise,
        generator=gen,
        interpolant_input=interpolant_input,
    )
    z = torch.randn(shape, generator=replay) if noise == "gaussian" else torch.zeros(shape)
    assert_close(got, straight_flow_rule(net, obs, z, nfe, interpolant_input))
    assert_same_next_draw(gen, replay)


# ------------------------------------------------------------------------- two-pass samplers
def two_pass_rule(name, variant, net, obs, shape, nfe, noise, replay, ts, perturb):
    """Each docstring's inference rule. ``perturb`` replaces the first pass's output p."""
    zeros = torch.zeros(shape)
    if name == "tsd":  # one z, seen by both passes
        z = torch.randn(shape, generator=replay) if noise == "gaussian" else zeros
        p = perturb(pi(net, obs, z, 0))
        if variant == "main":  # a0 = pi(o, z, 0), a = pi(o, t* a0 + (1 - t*) z, t*)
            return p if nfe == 1 else pi(net, obs, ts * p + (1 - ts) * z, ts)
        return p / ts if nfe == 1 else pi(net, obs, p + (1 - ts) * z, ts)  # p trained to t* a
    p = perturb(pi(net, obs, zeros, 0))
    if name == "mip":  # a = pi(o, t* a0 + (1 - t*) z, t*), z = 0 unless noise = "gaussian"
        if nfe == 1:
            return p
        z = torch.randn(shape, generator=replay) if noise == "gaussian" else zeros
        return pi(net, obs, ts * p + (1 - ts) * z, ts)
    if name == "residual_regression" and variant == "main":  # first pass trained to a
        return p if nfe == 1 else pi(net, obs, ts * p, ts)
    if name == "residual_regression":  # appendix: p trained to t* a, fed back as is
        return p / ts if nfe == 1 else pi(net, obs, p, ts)
    if name in ("mip_dagger", "mip_dagger_obs"):  # p trained to t* a, second input t* p
        return p / ts if nfe == 1 else pi(net, obs, ts * p, ts)
    if name == "mip_nosup":  # p has no target of its own: returned as is
        return p if nfe == 1 else pi(net, obs, ts * p, ts)
    if name == "mip_obs":  # p ~ t* a stands in for I_t* = t* a + 0
        return p / ts if nfe == 1 else pi(net, obs, p, ts)
    raise AssertionError(name)


DEFAULT_VARIANT = {"residual_regression": "main", "tsd": "main", "mip_nosup": "printed"}
CASES = [
    (name, variant, noise)
    for name in TWO_PASS
    for variant in (None, *getattr(objectives.get(name), "VARIANTS", ()))
    for noise in objectives.get(name).NOISE_MODES
]


@pytest.mark.parametrize("act_shape", SHAPES)
@pytest.mark.parametrize("t_star", [None, 0.7])
@pytest.mark.parametrize("nfe", [1, 2])
@pytest.mark.parametrize(("name", "variant", "noise"), CASES)
def test_two_pass_sample_is_the_documented_rule(name, variant, noise, nfe, t_star, act_shape):
    net, obs, shape = setup(act_shape)
    options = ({} if variant is None else {"variant": variant}) | (
        {} if t_star is None else {"t_star": t_star}
    )
    gen, replay = torch.Generator().manual_seed(SEED), torch.Generator().manual_seed(SEED)
    got = objectives.get(name).sample(
        net, obs, act_shape, nfe=nfe, noise=noise, generator=gen, **options
    )
    want = two_pass_rule(
        name,
        variant or DEFAULT_VARIANT.get(name),
        net,
        obs,
        shape,
        nfe,
        noise,
        replay,
        T_STAR if t_star is None else t_star,
        lambda p: p,
    )
    assert_close(got, want)
    assert_same_next_draw(gen, replay)


@pytest.mark.parametrize("nfe", [1, 2])
@pytest.mark.parametrize(("name", "variant", "noise"), CASES)
def test_perturb_replaces_the_first_pass(name, variant, noise, nfe):
    """``perturb`` receives the first pass's output, and what it returns is used in its place."""
    net, obs, shape = setup((4, 2))
    offset = torch.randn(shape, generator=torch.Generator().manual_seed(3))
    seen, first = [], []  # what the sampler's perturb and the rule's were given

    def recorder(log):
        def perturb(p):
            log.append(p)
            return 1.5 * p + offset

        return perturb

    options = {} if variant is None else {"variant": variant}
    gen, replay = torch.Generator().manual_seed(SEED), torch.Generator().manual_seed(SEED)
    got = objectives.get(name).sample(
        net, obs, (4, 2), nfe=nfe, noise=noise, generator=gen, perturb=recorder(seen), **options
    )
    rule_variant = variant or DEFAULT_VARIANT.get(name)
    want = two_pass_rule(
        name, rule_variant, net, obs, shape, nfe, noise, replay, T_STAR, recorder(first)
    )
    assert len(seen) == 1
    assert_close(seen[0], first[0])
    assert_close(got, want)
    assert_same_next_draw(gen, replay)
    # The perturbation changes the result: the rule above is not blind to it.
    plain = objectives.get(name).sample(
        net,
        obs,
        (4, 2),
        nfe=nfe,
        noise=noise,
        generator=torch.Generator().manual_seed(SEED),
        **options,
    )
    assert (got - plain).abs().max() > 0.1


# ---------------------------------------------------------------- flow-map (shortcut) samplers
def jump(net, obs, x, s, t, slot):
    """X_{s,t}(x) = x + (t - s) net([o, t - s], x, slot time): the gap packed into obs."""
    n = obs.shape[0]
    packed = torch.cat([obs, torch.full((n, 1), t - s)], dim=1)
    return x + (t - s) * pi(net, packed, x, s if slot == "s" else t)


SLOTS = {"ctm": "s", "lmd": "s", "meanflow": "t"}  # the time each network's slot holds


@pytest.mark.parametrize("act_shape", SHAPES)
@pytest.mark.parametrize("noise", ["gaussian", "zero"])
@pytest.mark.parametrize("nfe", [None, 1, 2, 3])
@pytest.mark.parametrize("name", list(SLOTS))
def test_shortcut_samplers_jump_along_the_grid(name, nfe, noise, act_shape):
    """One jump X_{0,1}(z); two jumps X_{1/2,1}(X_{0,1/2}(z)) (the default); n jumps on k / n."""
    module = objectives.get(name)
    assert module.NOISE_MODES == ("gaussian", "zero") and module.DEFAULT_NOISE == "gaussian"
    _, obs, shape = setup(act_shape)
    net = ProbeNet(act_shape, obs_dim=3)  # the observation plus the packed gap t - s
    gen, replay = torch.Generator().manual_seed(SEED), torch.Generator().manual_seed(SEED)
    got = module.sample(net, obs, act_shape, nfe=nfe, noise=noise, generator=gen)
    assert net.calls == (nfe or 2)  # one network call per jump
    z = torch.randn(shape, generator=replay) if noise == "gaussian" else torch.zeros(shape)
    slot = SLOTS[name]
    if nfe == 1:
        want = jump(net, obs, z, 0.0, 1.0, slot)
    elif nfe in (None, 2):
        want = jump(net, obs, jump(net, obs, z, 0.0, 0.5, slot), 0.5, 1.0, slot)
    else:
        want = z
        for k in range(nfe):
            want = jump(net, obs, want, k / nfe, (k + 1) / nfe, slot)
    assert_close(got, want)
    assert_same_next_draw(gen, replay)
