"""Piecewise subspace projection from 50 samples (claim A3, appendix "Toy experiments").

Data. c in [0, 1] is cut into 10 intervals I_i = [i/10, (i+1)/10). Interval i has its own
rank-3 orthogonal projector P_i in R^{8x8} (the column space of an 8x3 Gaussian matrix drawn
from a generator seeded by ``seed``). The target is g(c) = P_{i(c)} f(c), with each of the 8
coordinates of f a sum of alternating sines and cosines with unit weights. g jumps between
subspaces at the boundaries c_j = j/10, j = 1..9. Training: 50 evenly spaced c (5 per
interval); evaluation: 2000 evenly spaced c.

Two configurations, so both sides of the frequency choice are visible:

- ``resolvable`` (default): K = 3 terms per coordinate, frequencies 1.0, 1.5, ..., 12.5 rad per
  unit c (24 distinct values, at most 2 periods on [0, 1]) and phases uniform in [0, 2 pi).
  50 evenly spaced points resolve frequencies up to the Nyquist limit pi * 49 = 154 rad.
- ``report``: the authors' configuration, K = 8 terms per coordinate, term m = 8 d + k of
  coordinate d taking frequency p_{2m} and phase p_{2m+1} / 10 with p_n the n-th prime
  (frequencies 2 ... 709 rad). 46 of its 64 frequencies lie above the Nyquist limit, so 50
  samples cannot determine f: every method is near chance on L2 (the report's ~1.4 is the
  rms of the target or worse). Its projectors are our own draws, not the authors'.

Metrics (``evaluate``). r(v, P) = ||(I - P) v|| / ||v|| is the fraction of a vector outside a
subspace (NaN where v = 0). With boundary windows W_j = [c_j - 0.03, c_j + 0.03] and
Pt_j the orthogonal projector onto span(P_{j-1}, P_j) (the two intervals meeting at c_j; top
2k = 6 left singular vectors of [P_{j-1}, P_j]), each averaged first over the points of a
window (or of its complement) and then over the 9 boundaries:

- ``l1``, ``l2``: mean |g_hat - g| and sqrt(mean (g_hat - g)^2) over all points and coordinates.
- ``boundary``: r(g_hat, Pt_j) for c in W_j. *Prediction form* ||(I - P) f_hat|| / ||f_hat||,
  the normalisation of the paper's appendix; the report uses the same form for this metric,
  so the quoted figures (0.009769 best, straight flow of the toy code) are this form. Inside
  the windows the prediction-form diagonal equals ``boundary``, so it is not repeated.
- ``diag_err``: r(g_hat - g, Pt_j) for c in W_j, the *error form* the authors' report uses for
  its "subspace diagonal" (the fraction of the error that leaves the local subspace).
- ``offdiag_pred`` / ``offdiag_err``: r(g_hat, Pt_j) / r(g_hat - g, Pt_j) for c outside W_j,
  i.e. each point tested against the subspaces of boundaries it does not belong to
  (cross-interval; large for every model: compare it with the ``ref:gaussian`` row).
- ``subspace_pred`` / ``subspace_err``: r(g_hat, P_{i(c)}) / r(g_hat - g, P_{i(c)}) over every
  evaluation point, with the point's own rank-3 projector: the most direct "off-subspace
  error". (The authors' code's "diagonal" is this error form, on 20 points per interval.)

Chance: a random direction in R^8 keeps a fraction of about sqrt(5/8) of its norm off a rank-3
projector's span and about sqrt(2/8) off a rank-6 one; the runner's ``ref:gaussian`` row
measures these on the same points (notebook 03 computes them).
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
    nanmean,
    residual_ratio,
    trig_sum,
)

NAME = "projection"
_PARAMS = {"dim": 8, "rank": 3, "n_intervals": 10, "window": 0.03}
CONFIGS = {
    "resolvable": Config(params={**_PARAMS, "terms": 3, "frequencies": "resolvable"}),
    "report": Config(params={**_PARAMS, "terms": 8, "frequencies": "primes"}),
}
OBJECTIVES = STANDARD_OBJECTIVES + REPORT_MATCHES
TABLE_METRICS = ("l2", "boundary", "diag_err", "offdiag_err", "subspace_pred", "subspace_err")
KEY_METRICS = ("l2", "boundary", "subspace_pred")
compare = None  # no curves to compare across objectives (sin_inverse has)


def first_primes(n: int) -> list[int]:
    """The first ``n`` primes (2, 3, 5, ...)."""
    primes: list[int] = []
    candidate = 2
    while len(primes) < n:
        if all(candidate % p for p in primes if p * p <= candidate):
            primes.append(candidate)
        candidate += 1
    return primes


def trig_parameters(
    rows: int, terms: int, kind: str, gen: torch.Generator
) -> tuple[torch.Tensor, torch.Tensor]:
    """Frequencies and phases ``(rows, terms)`` of ``rows`` sums of ``terms`` sines/cosines.

    ``kind="resolvable"``: frequencies 1.0, 1.5, 2.0, ... (rad per unit c), phases from
    ``gen``; ``kind="primes"``: term m takes frequency p_{2m} and phase p_{2m+1} / 10.
    """
    count = rows * terms
    if kind == "resolvable":
        freqs = 1.0 + 0.5 * torch.arange(count, dtype=torch.float64)
        phases = 2 * math.pi * torch.rand(count, generator=gen, dtype=torch.float64)
    elif kind == "primes":
        primes = torch.tensor(first_primes(2 * count), dtype=torch.float64)
        freqs, phases = primes[0::2], primes[1::2] / 10
    else:
        raise ValueError(f"unknown frequencies {kind!r}; valid: resolvable, primes")
    return freqs.reshape(rows, terms), phases.reshape(rows, terms)


def nyquist(n_train: int) -> float:
    """Highest frequency (rad per unit c) that ``n_train`` evenly spaced points on [0, 1]
    resolve: pi / spacing."""
    return math.pi * (n_train - 1)


def random_projectors(count: int, dim: int, rank: int, gen: torch.Generator) -> torch.Tensor:
    """``count`` orthogonal projectors ``(count, dim, dim)`` onto random rank-``rank`` subspaces."""
    basis, _ = torch.linalg.qr(torch.randn(count, dim, rank, generator=gen, dtype=torch.float64))
    return basis @ basis.transpose(1, 2)


def span_projector(first: torch.Tensor, second: torch.Tensor, rank: int) -> torch.Tensor:
    """Projector onto span(first, second): the top ``rank`` left singular vectors of the
    concatenated ``(d, 2d)`` matrix [first, second]."""
    u, _, _ = torch.linalg.svd(torch.cat([first, second], dim=1))
    top = u[:, :rank]
    return top @ top.T


def interval_index(c: torch.Tensor, n_intervals: int) -> torch.Tensor:
    """i(c) = floor(n c) clipped to [0, n - 1], for ``c (M, 1)``; returns ``(M,)`` long."""
    return (c[:, 0].double() * n_intervals).floor().long().clamp(0, n_intervals - 1)


def make_data(seed: int = 0, config: Config = CONFIGS["resolvable"]) -> Data:
    """Training and evaluation grids with g = P_{i(c)} f(c); projectors, windows and boundary
    projectors go into ``info``. Deterministic given ``seed`` and ``config``."""
    p = config.params
    gen = torch.Generator().manual_seed(seed)
    freqs, phases = trig_parameters(p["dim"], p["terms"], p["frequencies"], gen)
    projectors = random_projectors(p["n_intervals"], p["dim"], p["rank"], gen)

    def target(c):
        f = trig_sum(c[:, 0], freqs, phases, torch.ones_like(freqs)).double()
        own = projectors[interval_index(c, p["n_intervals"])]
        return torch.einsum("mij,mj->mi", own, f).float()

    c, c_eval = grid(0.0, 1.0, config.n_train), grid(0.0, 1.0, config.n_eval)
    bounds = torch.arange(1, p["n_intervals"], dtype=torch.float64) / p["n_intervals"]
    windows = (c_eval[:, 0].double()[None, :] - bounds[:, None]).abs() <= p["window"]
    pairs = zip(projectors[:-1], projectors[1:], strict=True)
    boundary_projectors = torch.stack([span_projector(a, b, 2 * p["rank"]) for a, b in pairs])
    info = {
        "config": config,
        "freqs": freqs,
        "projectors": projectors,
        "boundary_projectors": boundary_projectors,
        "windows": windows,
        "eval_interval": interval_index(c_eval, p["n_intervals"]),
    }
    return Data(c, target(c), c_eval, target(c_eval), info=info)


def subspace_metrics(pred: torch.Tensor, data: Data) -> dict[str, float]:
    """``boundary``, ``diag_err``, ``offdiag_pred``, ``offdiag_err``, ``subspace_pred`` and
    ``subspace_err`` of ``pred (M, 8)`` (definitions in the module docstring)."""
    info = data.info
    err = pred - data.eval_act
    own = info["projectors"][info["eval_interval"]]
    out = {
        "subspace_pred": nanmean(residual_ratio(pred, own)),
        "subspace_err": nanmean(residual_ratio(err, own)),
    }
    per_boundary: dict[str, list[float]] = {
        k: [] for k in ("boundary", "diag_err", "offdiag_pred", "offdiag_err")
    }
    for window, projector in zip(info["windows"], info["boundary_projectors"], strict=True):
        r_pred, r_err = residual_ratio(pred, projector), residual_ratio(err, projector)
        per_boundary["boundary"].append(nanmean(r_pred[window]))
        per_boundary["diag_err"].append(nanmean(r_err[window]))
        per_boundary["offdiag_pred"].append(nanmean(r_pred[~window]))
        per_boundary["offdiag_err"].append(nanmean(r_err[~window]))
    out.update({k: nanmean(torch.tensor(v)) for k, v in per_boundary.items()})
    return out


def evaluate(pred: torch.Tensor, data: Data, std: torch.Tensor | None = None) -> dict:
    """L1, L2 and the subspace metrics of ``pred (M, 8)`` (``std`` is unused)."""
    return {**l1_l2(pred, data.eval_act), **subspace_metrics(pred, data)}


def describe(data: Data) -> str:
    freqs = data.info["freqs"]
    limit = nyquist(len(data.train_obs))
    above = int((freqs > limit).sum())
    return (
        f"g(c) = P_i(c) f(c) in R^8, rank 3, 10 intervals; frequencies "
        f"{freqs.min():.1f}-{freqs.max():.0f} rad, {above}/{freqs.numel()} above the Nyquist "
        f"limit {limit:.0f} of {len(data.train_obs)} points; target rms "
        f"{data.eval_act.square().mean().sqrt():.3f}"
    )


CURVES = ("regression", "flow@9:zero", "straight_flow", "straight_flow[toy_code]@9", "mip")


def plot(preds: dict[str, dict], data: Data, summary: list[dict], path=None):
    """Coordinate 0 of g and of a few predictions; the off-subspace fraction
    r(g_hat, P_i(c)) along c with the boundaries marked; bars of ``boundary`` and
    ``subspace_pred`` per objective."""
    import matplotlib.pyplot as plt

    c = data.eval_obs[:, 0]
    own = data.info["projectors"][data.info["eval_interval"]]
    fig, axes = plt.subplots(1, 4, figsize=(18, 3.8))
    axes[0].plot(c, data.eval_act[:, 0], color="k", lw=2, label="truth")
    axes[0].scatter(data.train_obs[:, 0], data.train_act[:, 0], s=8, color="tab:red", zorder=3)
    for label in CURVES:
        if label in preds:
            pred = preds[label]["pred"]
            axes[0].plot(c, pred[:, 0], lw=1, label=label)
            axes[1].plot(c, residual_ratio(pred, own), lw=0.8, label=label)
    axes[0].set_title("coordinate 0 of g(c) (one seed)")
    axes[0].legend(fontsize=7)
    for j in range(1, 10):
        axes[1].axvline(j / 10, color="0.8", lw=0.5)
    axes[1].set_yscale("log")
    axes[1].set_title("||(I - P_i(c)) g_hat|| / ||g_hat|| along c")
    axes[0].set(xlabel="c (observation)", ylabel="g_0(c) (action coordinate 0)")
    axes[1].set(xlabel="c (observation)", ylabel="fraction off the own subspace")
    bar_chart(axes[2], summary, "boundary")
    bar_chart(axes[3], summary, "subspace_pred")
    fig.tight_layout()
    if path is not None:
        files.save_figure(fig, path, dpi=80)
    return fig
