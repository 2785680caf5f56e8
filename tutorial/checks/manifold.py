"""Checks for the exercises of ``tutorial/03_manifold_adherence.ipynb`` (claim A3).

Each check calls the student's function on inputs it builds itself and compares the answer
with the library (``toyexp.tasks.projection`` and ``toyexp.tasks.lie``).
"""

import torch

from toyexp.tasks import lie, projection
from toyexp.tasks._common import residual_ratio

from .guard import Against, call_without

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
