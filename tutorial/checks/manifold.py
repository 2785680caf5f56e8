"""Checks for the coursework of ``tutorial/03_manifold_adherence.ipynb`` (claims A4, A3).

**The lab** (graded) measures, on the circle toy (``toyexp.population.circle_data``), what a
second pass does with an error of the first pass, from scratch:

* ``check_pass_through``: the pass-through ratio ||s(a0 + delta) - s(a0)|| / ||delta|| of a
  two-pass network, s(x) = pi(o, t* x, t*), for perturbations delta = +-eps n of the first pass
  a0 = pi(o, 0, 0) off the circle (n = a0 / ||a0||, the circle's normal). Graded on networks
  whose second pass keeps a known fraction of the normal and of the tangential part of its
  input (so each typical mistake gives a value of its own) and on a small random MLP;
* ``check_training_offset``: how far off the scaled circle (radius t*) the input lies that the
  second pass of MIP, or of RR, is trained on, against what the library's loss feeds the
  network.

Both answers run through ``guard.call_without`` against ``LAB``: the library's objectives (and
their shared helpers) and the Push-T probes, which perturb first passes and measure off-manifold
norms. The notebook's short written answer is read, not graded here.

**The appendix's exercises** (practice, not graded: ``checks.practice``) are metrics of the
authors' toy report; each check calls the student's function on inputs it builds itself and
compares the answer with the library (``toyexp.tasks.projection`` and ``toyexp.tasks.lie``).
"""

import math

import torch

from toyexp import population
from toyexp.gcp import nets, objectives
from toyexp.tasks import lie, projection
from toyexp.tasks._common import residual_ratio

from .guard import Against, call_without, library_objectives

#: what each check grades against (the answer may not reach it: ``guard.call_without``)
RESIDUAL = Against("toyexp.tasks._common.residual_ratio")  # also projection.residual_ratio
SPAN = Against("toyexp.tasks.projection.span_projector")
#: with their helpers (lie.cosine) and the residual ratio they are built from
LIE = Against(
    "toyexp.tasks.lie.evaluate", "toyexp.tasks.lie.per_component",
    "toyexp.tasks._common.residual_ratio",
)  # fmt: skip


def check_residual_fraction(residual_fraction) -> None:
    """``residual_fraction(v (M, d), P (d, d)) -> (M,)``: ||(I - P) v|| / ||v|| per row."""
    p = torch.diag(torch.tensor([1.0, 1.0, 0.0, 0.0]))
    easy = torch.tensor([[3.0, 4.0, 0.0, 0.0], [0.0, 0.0, 1.0, 0.0], [1.0, 0.0, 0.0, 1.0]])
    got = call_without(residual_fraction, RESIDUAL, easy, p, what="residual_fraction")
    got = torch.as_tensor(got).double().flatten()
    want = torch.tensor([0.0, 1.0, 2**-0.5], dtype=torch.float64)
    assert got.shape == want.shape, f"expected one value per row ({len(want)}), got {got.shape}"
    assert torch.allclose(got, want, atol=1e-6), (
        f"for P = diag(1, 1, 0, 0): a vector inside span(P) gives 0, one orthogonal to it 1, "
        f"(1, 0, 0, 1) gives 1/sqrt(2); got {got.tolist()}. Divide by ||v||, not ||P v||."
    )
    data = projection.make_data(0)
    gen = torch.Generator().manual_seed(1)
    v = torch.randn(50, 8, generator=gen)
    p = data.info["projectors"][3].float()
    got = call_without(residual_fraction, RESIDUAL, v, p, what="residual_fraction")
    got = torch.as_tensor(got).double().flatten()
    assert torch.allclose(got, residual_ratio(v, p), atol=1e-5), "mismatch on random vectors"


def check_span_projector(span_projector) -> None:
    """``span_projector(P1 (d, d), P2 (d, d), rank) -> (d, d)``: the orthogonal projector onto
    span(P1) + span(P2)."""
    data = projection.make_data(0)
    first, second = data.info["projectors"][4], data.info["projectors"][5]
    got = call_without(span_projector, SPAN, first, second, 6, what="span_projector")
    got = torch.as_tensor(got).double()
    want = projection.span_projector(first, second, 6)
    assert got.shape == want.shape, f"expected a {tuple(want.shape)} matrix, got {tuple(got.shape)}"
    assert torch.allclose(got @ got, got, atol=1e-6), "a projector satisfies P @ P = P"
    assert torch.allclose(got, got.T, atol=1e-6), "an orthogonal projector is symmetric"
    assert torch.allclose(got, want, atol=1e-6), (
        "not the projector onto span(P1, P2): keep the top `rank` left singular vectors U of "
        "[P1, P2] and return U @ U.T (P1 + P2 is not a projector)"
    )


def check_lie_projection_error(lie_projection_error) -> None:
    """``lie_projection_error(pred (M, K, 2), axes (M, K, 2)) -> (M, K)``: the fraction of each
    predicted component off its unit rotation axis."""
    data = lie.make_data(0)
    axes = data.info["axes"].float()
    gen = torch.Generator().manual_seed(2)
    pred = data.eval_act + 0.3 * torch.randn(data.eval_act.shape, generator=gen)
    got = call_without(lie_projection_error, LIE, pred, axes, what="lie_projection_error")
    got = torch.as_tensor(got).double()
    assert got.shape == pred.shape[:2], f"expected shape {tuple(pred.shape[:2])}, got {got.shape}"
    want_mean = lie.evaluate(pred, data)["proj_mean"]
    assert abs(got.mean().item() - want_mean) < 1e-5, (
        f"mean projection error {got.mean().item():.5f}, expected {want_mean:.5f}. Remove the "
        "component along the axis, (pred . u) u, and divide the rest's norm by ||pred||."
    )
    sign_flipped = call_without(lie_projection_error, LIE, -pred, axes, what="lie_projection_error")
    assert torch.allclose(torch.as_tensor(sign_flipped).double(), got, atol=1e-6), (
        "the projection error must not depend on the sign of the prediction"
    )


def check_report_cosine_of_truth(report_cosine_of_truth) -> None:
    """``report_cosine_of_truth(data) -> float``: the report's "avg cos sim" (cosine with the
    unsigned axis u_i, averaged over points and components) of a perfect prediction."""
    for config in ("resolvable", "report"):
        data = lie.make_data(0, lie.CONFIGS[config])
        want = lie.evaluate(data.eval_act, data)["cos_axis"]
        got = float(call_without(report_cosine_of_truth, LIE, data, what="report_cosine_of_truth"))
        assert abs(got - want) < 1e-4, (
            f"[{config}] got {got:.4f}, expected {want:.4f}. The true component is w_i(c) u_i(c): "
            "its cosine with u_i is +1 or -1 depending on the sign of w_i(c)."
        )


# --- the lab: what a second pass lets through ------------------------------------------------

T_STAR = 0.9  # MIP's and RR's second-pass time (the objectives' default)
_OBJECTIVES = library_objectives(shared=False)
#: what the lab's answers are graded against: every library objective, the objectives' shared
#: helpers (``at_time``, ...), and the Push-T tools that perturb first passes and measure
#: off-manifold norms
LAB = Against(
    *_OBJECTIVES.functions,
    forbid=(*_OBJECTIVES.forbid, "minipusht.policies.probe.*", "minipusht.studies.stabilise.*"),
    label="the library's objectives (toyexp.gcp.objectives) and the Push-T probes "
    "(minipusht.policies.probe, minipusht.studies.stabilise)",
)
#: float32 outputs of size ~1 differenced and divided by eps >= 0.05: rounding of ~1e-7 becomes
#: ~1e-5 relative; every typical mistake is off by 5% or more (1 / t*, eps, k_along / k_normal)
RTOL = 1e-3


class KnownResponse(torch.nn.Module):
    """A two-pass network whose pass-through ratios are known.

    First pass (``t = 0``): ``a0 = r c`` with ``c = (cos pi o, sin pi o)``, just inside the unit
    circle. Second pass, fed ``x`` at time ``t``: ``c + k_normal (y . c) c + k_along (y . u) u``
    with ``y = x / t - a0`` and ``u`` the circle's tangent at ``c``: it keeps the fraction
    ``k_normal`` of a first-pass error off the circle and ``k_along`` of one along it.
    Shapes: ``obs (B, 1)``, ``x (B, 2)``, ``t (B,)`` -> ``(B, 2)``.
    """

    def __init__(self, k_normal: float, k_along: float, r: float = 0.95):
        super().__init__()
        self.k_normal, self.k_along, self.r = k_normal, k_along, r

    def forward(self, obs: torch.Tensor, x: torch.Tensor, t: torch.Tensor) -> torch.Tensor:
        angle = math.pi * obs[:, :1]
        c = torch.cat([torch.cos(angle), torch.sin(angle)], dim=1)
        if bool((t == 0).all()):
            return self.r * c + 0 * x
        u = torch.stack([-c[:, 1], c[:, 0]], dim=1)
        y = x / t[:, None] - self.r * c
        normal, along = (y * c).sum(1, keepdim=True), (y * u).sum(1, keepdim=True)
        return c + self.k_normal * normal * c + self.k_along * along * u


class _Offset(torch.nn.Module):
    """A small random MLP plus (cos pi o, sin pi o): a nonlinear second pass whose first pass
    lies near the circle (so that its normal a0 / ||a0|| is well defined)."""

    def __init__(self, seed: int):
        super().__init__()
        torch.manual_seed(seed)
        self.mlp = nets.ConditionalMLP(1, 2, hidden=16, depth=1)

    def forward(self, obs, x, t):
        angle = math.pi * obs[:, :1]
        return self.mlp(obs, x, t) + torch.cat([torch.cos(angle), torch.sin(angle)], dim=1)


@torch.no_grad()
def _ratio(net, obs, eps, *, direction="normal", feed="scaled", per_delta=True, signs=(1, -1)):
    """The reference pass-through ratio (defaults) and the typical mistakes (the options)."""
    t0, t1 = torch.zeros(obs.shape[0]), torch.full((obs.shape[0],), T_STAR)
    a0 = net(obs, torch.zeros(obs.shape[0], 2), t0)
    n = a0 / a0.norm(dim=1, keepdim=True)
    if direction == "along":
        n = torch.stack([-n[:, 1], n[:, 0]], dim=1)

    def second(delta):
        x = {"scaled": T_STAR * (a0 + delta), "after": T_STAR * a0 + delta, "unscaled": a0 + delta}
        return net(obs, x[feed], t1)

    base = second(torch.zeros_like(a0))
    ratios = [(second(s * eps * n) - base).norm(dim=1) / (eps if per_delta else 1) for s in signs]
    return torch.stack(ratios).mean().item()


#: typical mistakes of the pass-through ratio, each with its hint
PASS_THROUGH_MISTAKES = (
    ({"per_delta": False}, "divide by ||delta|| = eps: the ratio is per unit of perturbation"),
    (
        {"direction": "along"},
        "that perturbation runs along the circle (the data manifold): "
        "perturb off it, along the normal n = a0 / ||a0||",
    ),
    (
        {"feed": "after"},
        "the perturbation is the first pass's: feed the second pass "
        "t* (a0 + delta), not t* a0 + delta",
    ),
    (
        {"feed": "unscaled"},
        "the second pass is fed t* times the (perturbed) first pass, "
        "t* (a0 + delta) (Eq. pimip_inference), not a0 + delta",
    ),
    ({"signs": (1,)}, "average over both signs, delta = +eps n and -eps n"),
)


def check_pass_through(my_pass_through) -> None:
    """``my_pass_through(net, obs (B, 1), eps, t_star=0.9) -> float``: the mean over the rows
    and both signs of ||s(a0 + delta) - s(a0)|| / ||delta||, a0 = pi(o, 0, 0), s(x) =
    pi(o, t* x, t*), delta = +-eps a0 / ||a0||."""
    obs = torch.linspace(-0.95, 0.95, 64)[:, None]
    # the nonlinear networks first: there each mistake gives a value of its own (on the known
    # responses, a0 + delta and t* a0 + delta give the same one)
    cases = [(_Offset(seed), eps) for seed, eps in ((0, 0.1), (1, 0.3))]
    cases += [(KnownResponse(0.1, 0.9), 0.05), (KnownResponse(0.6, 1.0), 0.2)]
    for net, eps in cases:
        got = call_without(my_pass_through, LAB, net, obs, eps, what="my_pass_through")
        got = float(got)
        want = _ratio(net, obs, eps)
        if math.isclose(got, want, rel_tol=RTOL):
            continue
        for options, hint in PASS_THROUGH_MISTAKES:
            if math.isclose(got, _ratio(net, obs, eps, **options), rel_tol=RTOL):
                raise AssertionError(f"pass-through {got:.4f}, expected {want:.4f}: {hint}")
        known = ""
        if isinstance(net, KnownResponse):
            known = f" (this network keeps {net.k_normal:g} of an error off the circle)"
        raise AssertionError(
            f"pass-through {got:.4f} at eps = {eps:g}, expected {want:.4f}{known}: a0 = "
            "net(obs, 0, 0) (t = 0), delta = +-eps a0 / ||a0||, the second pass fed t* (a0 + "
            "delta) at t = t*, the change of its output divided by eps, averaged over the rows "
            "and both signs"
        )


def second_pass_input(name: str, act: torch.Tensor, seed: int) -> torch.Tensor:
    """What ``name``'s library loss feeds the network at ``t > 0`` (its second pass), with the
    generator of ``seed``: read off a stand-in network. ``act (B, 2)`` -> ``(B, 2)``."""
    seen = {}

    def spy(obs, x, t):
        if bool((t > 0).all()):
            seen["x"] = x.detach()
        return torch.zeros_like(x)  # the output is never used: only the input is read

    gen = torch.Generator().manual_seed(seed)
    objectives.get(name).loss(spy, torch.zeros(act.shape[0], 1), act, generator=gen)
    return seen["x"]


def check_training_offset(my_training_offset) -> None:
    """``my_training_offset(name, act (B, 2), generator, t_star=0.9) -> (B,)``: the distance
    ||| x || - t*| of each second-pass training input x of ``name`` ("mip" or
    "residual_regression") from the scaled circle of radius t*, z drawn as
    ``torch.randn(act.shape, generator=generator)``."""
    _, act = population.circle_data(500, torch.Generator().manual_seed(3))
    for seed, name in ((0, "mip"), (1, "residual_regression"), (2, "mip")):
        x = second_pass_input(name, act, seed)
        want = (x.norm(dim=1) - T_STAR).abs()
        gen = torch.Generator().manual_seed(seed)
        got = call_without(my_training_offset, LAB, name, act, gen, what="my_training_offset")
        got = torch.as_tensor(got).float()
        assert got.shape == want.shape, (
            f"expected one distance per action {tuple(want.shape)}, got {tuple(got.shape)}"
        )
        # 1e-5: float32 norms of inputs of size ~1 (the two sides compute them alike)
        if torch.allclose(got, want, atol=1e-5):
            continue
        z = torch.randn(act.shape, generator=torch.Generator().manual_seed(seed))
        noised = T_STAR * act + (1 - T_STAR) * z
        mistakes = [
            ((x.norm(dim=1) - 1).abs(), "the second pass's inputs lie around t* times the "
             "circle (radius t*), not around the unit circle"),
            (x.norm(dim=1) - T_STAR, "a distance is never negative: take | ||x|| - t* |"),
        ]  # fmt: skip
        if name == "mip":
            mistakes += [
                ((T_STAR * act + z).norm(dim=1).sub(T_STAR).abs(), "the noise enters I_t* as "
                 "(1 - t*) z, not z"),
                ((act + (1 - T_STAR) * z).norm(dim=1).sub(T_STAR).abs(), "the paper's "
                 "interpolant is I_t* = t* a + (1 - t*) z (Eq. mip_training), not a + (1 - t*) z"),
            ]  # fmt: skip
        else:
            no_noise = (
                "RR's second pass is trained on E[I_t*] = t* a, the expectation over z: no noise"
            )
            mistakes += [((noised.norm(dim=1) - T_STAR).abs(), no_noise),
                         ((T_STAR * act + z).norm(dim=1).sub(T_STAR).abs(), no_noise)]  # fmt: skip
        for value, hint in mistakes:
            if torch.allclose(got, value, atol=1e-5):
                raise AssertionError(f"[{name}] {hint}")
        raise AssertionError(
            f"[{name}] distances off by up to {(got - want).abs().max().item():.3g}: MIP's second "
            "pass is trained on t* a + (1 - t*) z with z = torch.randn(act.shape, generator="
            "generator), RR's on t* a; return | ||x|| - t* | per row"
        )
