"""Components rotating at increasing speeds, from 50 samples (claim A3, appendix "Toy
experiments", "Lie algebra").

Data. Eight components in R^2 (a 16-D output, shaped ``(8, 2)``):

    f_i(c) = w_i(c) exp(alpha_i c A) e_1 = w_i(c) u_i(c),   u_i(c) = (cos alpha_i c, sin alpha_i c)

with A = [[0, -1], [1, 0]] the SO(2) generator, e_1 = (1, 0), alpha_i = 0, 2 pi / 7, ..., 2 pi
(increasing: component 8 turns once over [0, 1], component 1 not at all) and scalar weights
w_i(c), each a sum of alternating sines and cosines with unit weights. c in [0, 1]; 50 evenly
spaced training points, 2000 evenly spaced evaluation points. The weights change sign, so the
true component points along +u_i or -u_i.

- ``resolvable`` (default): 3 terms per weight, frequencies 1.0, 1.5, ..., 12.5 rad with phases
  drawn from a generator seeded by ``seed``; the fastest term of any component is below
  12.5 + 2 pi = 19 rad, far under the Nyquist limit 154 rad of 50 points.
- ``report``: the authors' weights, 8 terms per weight, term m taking frequency p_{2m} and
  phase p_{2m+1} / 10 (p_n the n-th prime; frequencies up to 709 rad, 46 of 64 above the
  Nyquist limit): 50 samples cannot determine w_i and every method is near chance on L2. (The
  authors rotate a random unit vector rather than e_1; by rotation symmetry that only turns
  the output plane.)

Metrics (``evaluate``), per component i and evaluation point c, then averaged over c per
component:

- ``l1``, ``l2``: mean |f_hat - f| and sqrt(mean (f_hat - f)^2) over all points and coordinates.
- ``cos_mean`` / ``cos_min``: the plain cosine similarity cos(f_hat_i(c), f_i(c)) between the
  predicted component and its true vector (sign included), averaged over c per component,
  then the mean / the minimum over the 8 components. 1 for a perfect prediction.
- ``proj_mean`` / ``proj_max``: the projection error ||(I - u_i u_i^T) f_hat_i|| / ||f_hat_i||
  (the fraction of the prediction off the true rotation axis), per-component mean over c,
  then mean / max over components. 0 for a perfect prediction, ~0.64 for a random direction.
- ``cos_axis``: the authors' report's "avg cos sim": cos(f_hat_i, u_i) against the *unsigned*
  axis u_i, ignoring the sign of w_i. Since cos(f_hat_i, f_i) = sign(w_i) cos(f_hat_i, u_i),
  a perfect prediction scores the average of sign(w_i(c)), near 0 for weights that oscillate
  around 0: that is why the report's values sit near 0.05 for every method, and why this
  metric cannot rank methods. (The runner's ``ref:truth`` row prints the perfect score.) In
  2-D, |cos(f_hat_i, u_i)| = sqrt(1 - proj_i^2), so the projection error carries the
  information the unsigned cosine would.

The min/max aggregations are over components (as in the authors' code), not over points.
"""

import math

import torch

from ..plumbing import files
from ._common import (
    REPORT_MATCHES,
    STANDARD_OBJECTIVES,
    Config,
    Data,
    bar_chart,
    grid,
    l1_l2,
    residual_ratio,
    trig_sum,
)
from .projection import nyquist, trig_parameters

NAME = "lie"
_PARAMS = {"components": 8, "alpha_max": 2 * math.pi}
CONFIGS = {
    "resolvable": Config(params={**_PARAMS, "terms": 3, "frequencies": "resolvable"}),
    "report": Config(params={**_PARAMS, "terms": 8, "frequencies": "primes"}),
}
OBJECTIVES = STANDARD_OBJECTIVES + REPORT_MATCHES
TABLE_METRICS = ("l2", "cos_mean", "cos_min", "proj_mean", "proj_max", "cos_axis")
KEY_METRICS = ("l2", "proj_mean", "cos_mean")
compare = None  # no curves to compare across objectives (sin_inverse has)


def axes_at(c: torch.Tensor, alphas: torch.Tensor) -> torch.Tensor:
    """u_i(c) = exp(alpha_i c A) e_1 for ``c (M, 1)`` and ``alphas (K,)``; returns ``(M, K, 2)``."""
    angle = c.double() * alphas.double()[None, :]
    return torch.stack([angle.cos(), angle.sin()], dim=-1)


def make_data(seed: int = 0, config: Config = CONFIGS["resolvable"]) -> Data:
    """Training and evaluation grids with f = (w_i(c) u_i(c))_i, shaped ``(M, 8, 2)``;
    ``info`` holds the axes u_i(c) and weights w_i(c) at the evaluation points."""
    p = config.params
    gen = torch.Generator().manual_seed(seed)
    freqs, phases = trig_parameters(p["components"], p["terms"], p["frequencies"], gen)
    alphas = torch.linspace(0.0, p["alpha_max"], p["components"], dtype=torch.float64)

    def weights(c):
        return trig_sum(c[:, 0], freqs, phases, torch.ones_like(freqs)).double()

    def target(c):
        return (weights(c)[..., None] * axes_at(c, alphas)).float()

    c, c_eval = grid(0.0, 1.0, config.n_train), grid(0.0, 1.0, config.n_eval)
    info = {
        "config": config,
        "freqs": freqs,
        "alphas": alphas,
        "axes": axes_at(c_eval, alphas),
        "weights": weights(c_eval),
    }
    return Data(c, target(c), c_eval, target(c_eval), info=info)


def cosine(a: torch.Tensor, b: torch.Tensor) -> torch.Tensor:
    """Cosine similarity along the last dimension; NaN where either vector is 0."""
    a, b = a.double(), b.double()
    norms = a.norm(dim=-1) * b.norm(dim=-1)
    cos = (a * b).sum(dim=-1) / norms
    return torch.where(norms > 1e-12, cos, torch.full_like(cos, math.nan))


def per_component(pred: torch.Tensor, data: Data) -> dict[str, torch.Tensor]:
    """Per-component means over c ``(K,)`` of the plain cosine, the unsigned-axis cosine and
    the projection error of ``pred (M, K, 2)``."""
    axes = data.info["axes"]
    m, k, _ = pred.shape
    projector = axes[..., :, None] * axes[..., None, :]  # (M, K, 2, 2)
    proj = residual_ratio(pred.reshape(m * k, 2), projector.reshape(m * k, 2, 2)).reshape(m, k)
    return {
        "cos": cosine(pred, data.eval_act).nanmean(dim=0),
        "cos_axis": cosine(pred, axes).nanmean(dim=0),
        "proj": proj.nanmean(dim=0),
    }


def evaluate(pred: torch.Tensor, data: Data, std: torch.Tensor | None = None) -> dict:
    """The metrics of the module docstring for ``pred (M, 8, 2)`` (``std`` is unused)."""
    comp = per_component(pred, data)
    return {
        **l1_l2(pred, data.eval_act),
        "cos_mean": comp["cos"].mean().item(),
        "cos_min": comp["cos"].min().item(),
        "proj_mean": comp["proj"].mean().item(),
        "proj_max": comp["proj"].max().item(),
        "cos_axis": comp["cos_axis"].mean().item(),
    }


def describe(data: Data) -> str:
    freqs = data.info["freqs"]
    limit = nyquist(len(data.train_obs))
    sign_mean = data.info["weights"].sign().mean().item()
    return (
        f"8 components w_i(c) exp(alpha_i c A) e_1, alpha up to 2 pi; weight frequencies "
        f"{freqs.min():.1f}-{freqs.max():.1f} rad, {int((freqs > limit).sum())}/{freqs.numel()} "
        f"above the Nyquist limit {limit:.0f}; target rms "
        f"{data.eval_act.square().mean().sqrt():.3f}; mean sign(w) {sign_mean:+.3f}"
    )


CURVES = ("regression", "flow@9:zero", "straight_flow", "straight_flow[toy_code]@9", "mip")


def plot(preds: dict[str, dict], data: Data, summary: list[dict], path=None):
    """Projection error per component against its speed alpha_i (one seed); the fastest
    component in its plane, truth vs predictions; bars of ``proj_mean`` and ``l2``."""
    import matplotlib.pyplot as plt

    alphas = data.info["alphas"]
    fig, axes = plt.subplots(1, 4, figsize=(18, 3.8))
    truth = data.eval_act[:, -1]
    axes[1].plot(truth[:, 0], truth[:, 1], color="k", lw=2, label="truth", zorder=5)
    for label in CURVES:
        if label in preds:
            pred = preds[label]["pred"]
            axes[0].plot(alphas, per_component(pred, data)["proj"], marker="o", label=label)
            axes[1].plot(pred[:, -1, 0], pred[:, -1, 1], lw=0.8, label=label)
    axes[0].set(xlabel="alpha_i (rotation speed)", ylabel="mean projection error")
    axes[0].set_title("projection error per component")
    axes[0].legend(fontsize=7)
    axes[1].set_aspect("equal")
    axes[1].set(xlabel="f_8 coordinate 1", ylabel="f_8 coordinate 2")
    axes[1].set_title("fastest component f_8(c) in its plane")
    bar_chart(axes[2], summary, "proj_mean")
    bar_chart(axes[3], summary, "l2")
    fig.tight_layout()
    if path is not None:
        files.save_figure(fig, path, dpi=80)
    return fig
