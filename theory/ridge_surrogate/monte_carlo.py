"""Monte Carlo fits of the two ridge regressions (claim R1).

The printed population closed forms are checked once more against sample fits: both ridge
problems are fitted on n draws of the generative model (mean-normalised loss), and each entry's
error is compared with its first-order sampling spread sd/sqrt(n) (:func:`influence_sd`). The
z-scores stay O(1) and the error falls like n^-1/2 iff the fits converge to the closed forms.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from tqdm.auto import tqdm

from theory.ridge_surrogate.problems import (
    RidgeProblem,
    generative_maps,
    paper_ridge_b,
    paper_ridge_c,
    population_moments,
    solve_ridge,
)


def sample_moments(
    p: RidgeProblem, n: int, rng: np.random.Generator, chunk: int = 200_000
) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """Mean-normalised sample moments from n draws of (o, eta, z), accumulated in chunks.

    Returns ``X^T X / n`` (2d, 2d), ``A^T X / n`` (d, 2d), and the first chunk's X (m, 2d) and
    a (m, d), from which :func:`influence_sd` estimates the sampling spread.
    """
    g, h, cov = generative_maps(p)
    chol = np.linalg.cholesky(cov)
    sxx = np.zeros((2 * p.d, 2 * p.d))
    sax = np.zeros((p.d, 2 * p.d))
    first_x = first_a = None
    done = 0
    while done < n:
        m = min(chunk, n - done)
        xi = rng.standard_normal((m, 3 * p.d)) @ chol.T
        x, a = xi @ g.T, xi @ h.T
        sxx += x.T @ x
        sax += a.T @ x
        if first_x is None:
            first_x, first_a = x, a
        done += m
    return sxx / n, sax / n, first_x, first_a


def influence_sd(
    p: RidgeProblem, lam: float, penalty: str, x: np.ndarray, a: np.ndarray
) -> np.ndarray:
    """Asymptotic per-entry standard deviation of sqrt(n) (Psi_hat - Psi) (d, 2d).

    Exactly ``Psi_hat - Psi = g_bar (S_hat + lam D)^{-1}`` where ``g_bar`` is the sample mean of the
    zero-mean matrices ``(a_k - Psi X_k) X_k^T - lam Psi D``; to first order the error is the
    sample mean of ``h_k = g_k (S + lam D)^{-1}``, whose per-entry sd is estimated from the draws.
    """
    sigma_x, sigma_ax = population_moments(p)
    b, c = solve_ridge(sigma_x, sigma_ax, lam, penalty)
    psi = np.hstack([b, c])
    mask = np.zeros(2 * p.d)
    mask[: p.d] = penalty == "B"
    mask[p.d :] = penalty == "C"
    prec = np.linalg.inv(sigma_x + lam * np.diag(mask))
    resid = a - x @ psi.T  # (m, d)
    px = x @ prec  # (m, 2d), rows are (P X_k)^T since P is symmetric
    const = lam * psi * mask @ prec  # (d, 2d)
    h = resid[:, :, None] * px[:, None, :] - const[None]
    return h.std(axis=0)


@dataclass(frozen=True)
class MonteCarloRow:
    """One sample size of the Monte Carlo convergence study."""

    problem: str
    penalty: str
    n: int
    max_abs_err: float
    max_z: float


def monte_carlo(
    p: RidgeProblem,
    name: str,
    lam: float,
    sizes: tuple[int, ...],
    rng: np.random.Generator,
    progress: bool = False,
) -> list[MonteCarloRow]:
    """Fit both ridge regressions on n samples (mean-normalised loss) for each n in ``sizes``.

    ``max_z`` is the largest |entry error| divided by its predicted sd/sqrt(n)
    (:func:`influence_sd`); it stays O(1) iff the fit converges to the population closed form at
    the n^-1/2 rate.
    """
    rows = []
    for n in tqdm(sizes, desc=f"ridge Monte Carlo ({name})", disable=not progress, leave=False):
        sxx, sax, x0, a0 = sample_moments(p, n, rng)
        for penalty in ("B", "C"):
            b_hat, c_hat = solve_ridge(sxx, sax, lam, penalty)
            if penalty == "B":
                b_pop, c_pop = paper_ridge_b(p, lam, simplified=True)
            else:
                b_pop, c_pop = paper_ridge_c(p, lam)
            err = np.hstack([b_hat - b_pop, c_hat - c_pop])
            sd = influence_sd(p, lam, penalty, x0, a0)
            rows.append(
                MonteCarloRow(
                    name,
                    penalty,
                    n,
                    float(np.abs(err).max()),
                    float((np.abs(err) / (sd / np.sqrt(n))).max()),
                )
            )
    return rows


def convergence_slope(rows: list[MonteCarloRow]) -> float:
    """Least-squares slope of log(max |error|) against log(n)."""
    n = np.log([r.n for r in rows])
    e = np.log([r.max_abs_err for r in rows])
    return float(np.polyfit(n, e, 1)[0])
