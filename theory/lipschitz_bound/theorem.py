"""Theorem ``thm:lipschitz``, its t = 1 form ``eq:holder`` and ``thm:informal``, checked (E2).

Paper appendix ``app:theory``:

* ``thm:lipschitz``: ||M_t|| <= int_0^t weight(s, t) ||E_s|| ds at every t, in the operator and
  Frobenius norms (:func:`theorem_excess`), and its equality for Gaussian targets with constant
  isotropic covariance (:func:`theorem_tightness_gap`);
* ``eq:holder``: ||M_1|| <= sqrt(1 + 1/kappa) int_0^1 ||E_s|| ds (:func:`holder_excess`), and the
  Hoelder step max_s 1/sqrt(kappa(1-s)^2 + s^2) = sqrt(1 + 1/kappa) on a dense kappa grid
  (:func:`holder_grid_check`);
* ``thm:informal``: ||d/do Phi|| <= L sqrt(1 + 1/kappa), with L the supremum of ||E_s|| along the
  trajectory (:func:`informal_excess`).

Each figure reads a precomputed :class:`~theory.lipschitz_bound.grid.Grid` (of Gaussian runs, or
of mixture runs for the functions that take ``norms``); :func:`theorem_rows` turns them into the
Gaussian rows, :func:`~theory.lipschitz_bound.mixture_checks.mixture_checks` into the mixture
rows. How tight each bound is: :func:`tightness_rows` (per family, kappa and z),
:func:`scalar_tightness` (a scalar Gaussian by adaptive quadrature, any kappa) and
:func:`tightness_summary` (the info rows).
"""

from __future__ import annotations

import numpy as np
import scipy.integrate

from theory.check_table import CheckResult, info, verify
from theory.lipschitz_bound.closed_forms import holder_constant
from theory.lipschitz_bound.grid import GaussianGrid, Grid, Worst
from theory.lipschitz_bound.numerics import NORMS, BoundTerms, richardson_tol


def time_weighted_ratio(
    fine: BoundTerms, coarse: BoundTerms, norm: str
) -> tuple[np.ndarray, np.ndarray]:
    """bound / true of ``thm:lipschitz`` and the bound's relative Richardson tolerance, both
    (N/4, B), at every node t > 0 common to the N- and N/2-step solutions."""
    b_f, b_c = fine.bound_t[norm][::2][1:], coarse.bound_t[norm][1:]
    true = fine.true_t[norm][::2][1:]
    return b_f / true, richardson_tol(b_f, b_c) / b_f


def t1_forms(fine: BoundTerms, norm: str) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """||M_1|| (B,), and bound / ||M_1|| of ``eq:holder`` and of ``thm:informal`` (B,).

    Unlike the time-weighted bound, no target attains these two forms (see the tightness rows), so
    the rows built on them compare without the quadrature error, which cannot flip them.
    """
    m1 = fine.true_t[norm][-1]
    holder = holder_constant(fine.kappa) * fine.int_e[norm] / m1
    informal = holder_constant(fine.kappa) * fine.sup_e[norm] / m1
    return m1, holder, informal


def theorem_excess(grid: Grid, norms: tuple[str, ...]) -> Worst:
    """``thm:lipschitz`` at every common node t > 0 against the exact ||M_t||: the largest
    1 - bound/true - tol over runs and ``norms``, and the (tightest) run and norm where it is."""
    worst = Worst()
    for run in grid.runs:
        for norm in norms:
            ratio, tol_rel = time_weighted_ratio(run.fine, run.coarse, norm)
            worst.add(float((1 - ratio - tol_rel).max()), f"{run.name} ({norm})")
    return worst


def theorem_tightness_gap(grid: GaussianGrid) -> float:
    """``thm:lipschitz`` as an equality: max |bound/true - 1| - tol over the families with constant
    isotropic covariance, both norms.

    There E_s = (1-s) S_s^{-1} dmu and Lambda_{s,t} = sqrt(S_t/S_s) I, so every step of the proof
    is an equality (see the sympy rows).
    """
    gaps = [-np.inf]
    for run in grid.runs:
        for norm in NORMS if run.target.isotropic_constant else ():
            ratio, tol_rel = time_weighted_ratio(run.fine, run.coarse, norm)
            gaps.append(float((np.abs(ratio - 1) - tol_rel).max()))
    return max(gaps)


def _t1_form_excess(grid: Grid, norms: tuple[str, ...], form: int) -> float:
    """max of 1 - bound/true for entry ``form`` of :func:`t1_forms` over runs and ``norms``."""
    excess = [float((1 - t1_forms(run.fine, n)[form]).max()) for run in grid.runs for n in norms]
    return max([-np.inf] + excess)


def holder_excess(grid: Grid, norms: tuple[str, ...]) -> float:
    """``eq:holder``, the t = 1 form, against the exact ||M_1||: the largest 1 - bound/true."""
    return _t1_form_excess(grid, norms, 1)


def informal_excess(grid: Grid, norms: tuple[str, ...]) -> float:
    """``thm:informal`` with L = max_s ||E_s|| on the trajectory: the largest 1 - bound/true."""
    return _t1_form_excess(grid, norms, 2)


def theorem_rows(grid: GaussianGrid) -> list[CheckResult]:
    """The rows of ``thm:lipschitz``, its equality case, ``eq:holder`` and ``thm:informal``."""
    thm = theorem_excess(grid, NORMS)
    return [
        verify(
            "E2",
            "thm:lipschitz, every t (op, fro)",
            "||M_t|| <= int_0^t weight(s,t) ||E_s|| ds",
            "max(1 - bound/true - tol)",
            thm.value,
            0.0,
            f"{grid.description}; tightest: {thm.where}",
        ),
        verify(
            "E2",
            "thm:lipschitz is tight (constant isotropic Sigma)",
            "||M_t|| = int_0^t weight(s,t) ||E_s|| ds",
            "max(|ratio - 1| - tol)",
            theorem_tightness_gap(grid),
            0.0,
            "scalar and isotropic vector Gaussians with constant covariance",
        ),
        verify(
            "E2",
            "eq:holder (t = 1 form)",
            "||M_1|| <= sqrt(1 + 1/k) int_0^1 ||E_s|| ds",
            "max(1 - bound/true)",
            holder_excess(grid, NORMS),
            0.0,
        ),
        verify(
            "E2",
            "thm:informal",
            "||d/do Phi|| <= L sqrt(1 + 1/k), L = max_s ||E_s|| on the trajectory",
            "max(1 - bound/true)",
            informal_excess(grid, NORMS),
            0.0,
        ),
    ]


def tightness_rows(grid: GaussianGrid) -> list[dict[str, object]]:
    """bound / true ||d/do Phi_{0,1}|| of the three forms, one row per family, norm, kappa and z."""
    rows: list[dict[str, object]] = []
    for run in grid.runs:
        for norm in NORMS:
            m1, holder, informal = t1_forms(run.fine, norm)
            for i, k in enumerate(run.kappa):
                rows.append(
                    {
                        "target": run.name,
                        "norm": norm,
                        "kappa": float(k),
                        "z_index": i % grid.cfg.n_z,
                        "true": float(m1[i]),
                        "time_weighted_ratio": float(run.fine.bound_t[norm][-1, i] / m1[i]),
                        "holder_ratio": float(holder[i]),
                        "informal_ratio": float(informal[i]),
                    }
                )
    return rows


def holder_grid_check() -> CheckResult:
    """The Hoelder step on a dense grid of kappa (the sympy rows prove it; this one would catch a
    minimiser outside [0, 1])."""
    s_dense = np.linspace(0.0, 1.0, 200_001)
    worst = 0.0
    for k in np.logspace(-4, 4, 401):
        mx = (1 / np.sqrt(k * (1 - s_dense) ** 2 + s_dense**2)).max()
        worst = max(worst, abs(mx / holder_constant(k) - 1))
    # The grid misses the minimiser by <= 2.5e-6 and the function is quadratic there, so the
    # grid maximum is low by at most (1 + k) (2.5e-6)^2 relative: ~6e-8 at k = 1e4.
    return verify(
        "E2",
        "Hoelder step, dense kappa grid",
        "max_s 1/sqrt(k(1-s)^2+s^2) = sqrt(1+1/k) for all k > 0",
        "max rel err",
        worst,
        1e-6,
        "kappa in [1e-4, 1e4]",
    )


def scalar_tightness(kappas: np.ndarray) -> dict[str, np.ndarray]:
    """Ratios of the three bounds to |d/do Phi_{0,1}| for a scalar Gaussian with constant
    variance 1/kappa, by adaptive quadrature (any kappa).

    With |dmu| = 1: the true value is 1 and E_s = (1-s)/S_s, S_s = (1-s)^2 + s^2/kappa; the
    time-weighted bound equals 1 (sympy rows); the t = 1 form is sqrt(1+1/kappa) int_0^1 E_s ds;
    the informal form sqrt(1+1/kappa) max_s E_s.
    """
    holder, informal = [], []
    for k in kappas:
        sig2 = 1 / k

        def e(s, sig2=sig2):
            return (1 - s) / ((1 - s) ** 2 + s**2 * sig2)

        peak = 1 - np.sqrt(sig2 / (1 + sig2))  # zero of dE/ds
        integral = scipy.integrate.quad(e, 0, 1, points=[peak], limit=200, epsabs=0, epsrel=1e-12)[
            0
        ]
        holder.append(holder_constant(k) * integral)
        informal.append(holder_constant(k) * e(peak))
    return {
        "kappa": kappas,
        "time_weighted_ratio": np.ones_like(kappas),
        "holder_ratio": np.array(holder),
        "informal_ratio": np.array(informal),
    }


def tightness_summary(
    tight_rows: list[dict[str, object]], kappas: tuple[float, ...]
) -> list[CheckResult]:
    """Info rows: bound / true at the ends and middle of the kappa grid (operator norm)."""
    results = []
    rows = [r for r in tight_rows if r["norm"] == "op"]
    for label in ("scalar/linear/constant", "vector/sin/anisotropic", "vector/sin/o-dependent"):
        for k in sorted({min(kappas), 1.0, max(kappas)}):
            sel = [r for r in rows if r["target"] == label and np.isclose(r["kappa"], k)]
            if not sel:
                continue
            med = {
                key: float(np.median([r[key] for r in sel]))
                for key in ("time_weighted_ratio", "holder_ratio", "informal_ratio")
            }
            results.append(
                info(
                    "E2",
                    f"tightness {label}, kappa={k:g}",
                    "bound / true ||d/do Phi_{0,1}|| (median over z)",
                    "time-weighted ratio",
                    med["time_weighted_ratio"],
                    f"t=1 form {med['holder_ratio']:.3g}, informal {med['informal_ratio']:.3g}",
                )
            )
    sa = scalar_tightness(np.array([1e6]))
    results.append(
        info(
            "E2",
            "variance -> 0 (scalar, kappa=1e6)",
            "informal bound / true grows like sqrt(kappa)/2, the t=1 form like log sqrt(kappa)",
            "informal ratio",
            float(sa["informal_ratio"][0]),
            f"t=1 form {sa['holder_ratio'][0]:.3g}, time-weighted 1; "
            f"sqrt(kappa)/2 = {np.sqrt(1e6) / 2:.0f}",
        )
    )
    return results
