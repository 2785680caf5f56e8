"""The supporting lemmas of Theorem ``thm:lipschitz``, one check each on the Gaussian grid (E2).

Paper appendix ``app:theory``, subsection "Supporting lemmas", in the order of the argument:

* the flow map itself (RK4 against the exact Phi_{0,t}), on which every other check rests;
* the first Lemma, the sensitivity ODE dM/dt = A_t M_t + E_t, M_0 = 0;
* ``eq:Lambda ode`` and Lambda_{s,t} = d/dx Phi_{s,t};
* the second Lemma, M_t = int_0^t Lambda_{s,t} E_s ds (``eq:M_t bound`` follows from it by the
  triangle inequality);
* ``lemma: Lambda bound``, ||Lambda_{s,t}||_op <= exp(int_s^t ||A||_op);
* Theorem ``thm:Max Daniel``, d/dx b*_t <= f(kappa, t) I, and its equality for Gaussians;
* ``lemma:avg velocity bound``: its step from the one-sided bound to ||A_t||_op <= f, and its
  conclusion int_s^t ||A||_op <= log(weight), both tested against counterexamples;
* the corrections the theorem's proof needs instead: int_s^t mu_2(A) <= log(weight) with the
  logarithmic norm mu_2(A) = lambda_max((A + A^T)/2), and ||Lambda_{s,t}||_op <= weight.

Each function reads the precomputed :class:`~theory.lipschitz_bound.grid.Grid` of Gaussian runs
and returns the figure its row of the table compares with a tolerance; :func:`lemma_rows` turns
the figures into the rows, with the statement, metric and tolerance of each. Numeric
tolerances are Richardson estimates of the RK4 and Simpson errors (from the runs with N and N/2
steps) plus round-off; inequalities are measured as max(LHS - RHS - tol), which is <= 0 iff the
statement holds on the grid.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

from theory.check_table import CheckResult, refute, verify
from theory.lipschitz_bound.grid import GaussianGrid, GaussianRun, LambdaRecord, Worst
from theory.lipschitz_bound.numerics import (
    ERROR_OVER_TOL,
    error_over_tol,
    flow_error,
    richardson_tol,
    sensitivity_error,
)


def _max_over_runs(grid: GaussianGrid, figure: Callable[[GaussianRun], float]) -> float:
    """The largest ``figure(run)`` over the target families."""
    return max([-np.inf] + [figure(run) for run in grid.runs])


def _max_over_records(grid: GaussianGrid, figure: Callable[[LambdaRecord], np.ndarray]) -> float:
    """The largest entry of ``figure(record)`` over families, recorded t and start nodes s <= t."""
    return max([-np.inf] + [float(np.max(figure(rec))) for run in grid.runs for rec in run.records])


def flow_map_error(grid: GaussianGrid) -> float:
    """RK4 trajectory against the exact flow map Phi_{0,t} = t mu + S_t^{1/2} z (error / tol)."""
    return _max_over_runs(grid, lambda run: flow_error(run.fine, run.coarse))


def sensitivity_ode_error(grid: GaussianGrid) -> float:
    """The first Lemma: M_t of the sensitivity ODE against the exact d/do Phi_{0,t} (error/tol)."""
    return _max_over_runs(grid, lambda run: sensitivity_error(run.fine, run.coarse))


def lambda_jacobian_error(grid: GaussianGrid) -> float:
    """``eq:Lambda ode`` from every start node s against the exact d/dx Phi_{s,t} (error / tol)."""
    return _max_over_records(grid, lambda rec: error_over_tol(rec.lam, rec.lam_c, rec.exact, 2))


def representation_error(grid: GaussianGrid) -> float:
    """The second Lemma: int_0^t Lambda_{s,t} E_s ds (Simpson over the start nodes) against the
    exact M_t at the recorded t > 0 (error / tol)."""

    def error(run: GaussianRun) -> float:
        fine, coarse = run.fine, run.coarse
        exact = fine.m_exact[fine.sol.records][1:]
        return error_over_tol(fine.repr_int[1:], coarse.repr_int[1:], exact, 2)

    return _max_over_runs(grid, error)


def lambda_bound_excess(grid: GaussianGrid) -> float:
    """``lemma: Lambda bound`` as printed: ||Lambda_{s,t}||_op - exp(int_s^t ||A||_op) - tol.

    tol adds the Richardson estimates of the RK4 Lambda and of the Simpson integral (the latter
    times exp(int), the derivative of the right-hand side).
    """

    def excess(rec: LambdaRecord) -> np.ndarray:
        tol_int = np.exp(rec.int_op) * richardson_tol(rec.int_op, rec.int_op_c)
        tol = richardson_tol(rec.lam_op, rec.lam_op_c) + tol_int
        return rec.lam_op - np.exp(rec.int_op) - tol

    return _max_over_records(grid, excess)


def contractivity_excess(grid: GaussianGrid) -> float:
    """Theorem ``thm:Max Daniel``, d/dx b*_t <= f(kappa, t) I: max of mu_2(A_t) - f at the nodes."""
    return _max_over_runs(grid, lambda run: float((run.a_mu - run.f).max()))


def contractivity_gap(grid: GaussianGrid) -> float:
    """max |lambda_max(A_t) - f(kappa, t)|: for a Gaussian target the one-sided bound of
    ``thm:Max Daniel`` is attained, A_t = (t Sigma - (1-t) I) S_t^{-1} having top eigenvalue
    f(1/lambda_max(Sigma), t)."""
    return _max_over_runs(grid, lambda run: float(np.abs(run.a_mu - run.f).max()))


def avg_velocity_step_violation(grid: GaussianGrid) -> float:
    """The step of ``lemma:avg velocity bound`` from d/dx b* <= f I to ||d/dx b*||_op <= f:
    max of ||A_t||_op - f.

    A one-sided bound does not bound the operator norm: at t = 0, d/dx b* = -I for every target,
    so ||A_0||_op = 1 while f(kappa, 0) = -1.
    """
    return _max_over_runs(grid, lambda run: float((run.a_op - run.f).max()))


@dataclass(frozen=True)
class Violations:
    """How a printed inequality fails on the grid: the largest violation beyond the tolerance
    (``worst.value``, located by ``worst.where``) and the count of violated points."""

    worst: Worst
    n_violated: int
    n_points: int


def avg_velocity_violations(grid: GaussianGrid) -> Violations:
    """The conclusion of ``lemma:avg velocity bound``, int_s^t ||A||_op <= log(weight(s, t)),
    at every pair s < t, kappa and z: LHS - RHS - (Simpson error of the integral).

    The left side is >= 0 while the right side is negative whenever
    kappa (1-t)^2 + t^2 < kappa (1-s)^2 + s^2.
    """
    worst = Worst()
    n_viol, n_pairs = 0, 0
    for run in grid.runs:
        for rec in run.records:
            sn = rec.s_nodes
            excess = rec.int_op - rec.log_w - richardson_tol(rec.int_op, rec.int_op_c)
            viol = excess[sn < rec.t_node]
            n_viol += int((viol > 0).sum())
            n_pairs += viol.size
            if viol.size:
                js, jb = np.unravel_index(np.argmax(viol), viol.shape)
                s = run.fine.sol.t[sn[sn < rec.t_node][js]]
                where = f"{run.name}, s={s:.2f}, t={rec.t:.2f}, kappa={run.kappa[jb]:g}"
                worst.add(float(viol.max()), where)
    return Violations(worst, n_viol, n_pairs)


def corrected_lemma_excess(grid: GaussianGrid) -> float:
    """``lemma:avg velocity bound`` with the logarithmic norm: int_s^t mu_2(A) - log(weight) - tol.

    mu_2(A) <= f follows from ``thm:Max Daniel`` and f integrates to log(weight) exactly, so this
    is the form the proof can use; for Gaussians it is an equality.
    """

    def excess(rec: LambdaRecord) -> np.ndarray:
        return rec.int_mu - rec.log_w - richardson_tol(rec.int_mu, rec.int_mu_c)

    return _max_over_records(grid, excess)


def corrected_lambda_excess(grid: GaussianGrid) -> float:
    """``lemma: Lambda bound`` with the log norm, ||Lambda_{s,t}||_op <= exp(int_s^t mu_2(A)),
    combined with the corrected lemma: ||Lambda_{s,t}||_op - weight(s, t) - tol."""

    def excess(rec: LambdaRecord) -> np.ndarray:
        tol = richardson_tol(rec.lam_op, rec.lam_op_c)
        return rec.lam_op - np.exp(rec.log_w) - tol

    return _max_over_records(grid, excess)


def contractivity_curves(grid: GaussianGrid) -> dict[str, np.ndarray]:
    """||A_t||_op, mu_2(A_t) and f(kappa, t) (N+1, B) along the "vector/linear/anisotropic"
    trajectories, for the contractivity figure (empty if that family is not on the grid)."""
    for run in grid.runs:
        if run.name == "vector/linear/anisotropic":
            return {
                "t": run.fine.sol.t,
                "kappa": run.kappa,
                "op_norm": run.a_op,
                "log_norm": run.a_mu,
                "f": run.f,
            }
    return {}


def lemma_rows(grid: GaussianGrid) -> list[CheckResult]:
    """One row per supporting lemma (and the flow map they rest on), in the order of the table."""
    desc = grid.description
    avg = avg_velocity_violations(grid)
    return [
        verify(
            "E2",
            "flow map: RK4 vs exact",
            "Phi_{0,t} = t mu + S_t^{1/2} z",
            ERROR_OVER_TOL,
            flow_map_error(grid),
            1.0,
            desc,
        ),
        verify(
            "E2",
            "Lemma (sensitivity ODE)",
            "dM/dt = A_t M_t + E_t, M_0 = 0",
            ERROR_OVER_TOL,
            sensitivity_ode_error(grid),
            1.0,
            desc,
        ),
        verify(
            "E2",
            "Lambda_{s,t} = d/dx Phi_{s,t}",
            "dLambda/dt = A_t Lambda, Lambda_{s,s} = I gives d/dx Phi_{s,t}",
            ERROR_OVER_TOL,
            lambda_jacobian_error(grid),
            1.0,
            "every start/record pair s <= t",
        ),
        verify(
            "E2",
            "Lemma M_t = int Lambda_{s,t} E_s ds",
            "M_t = int_0^t Lambda_{s,t} E_s ds",
            ERROR_OVER_TOL,
            representation_error(grid),
            1.0,
            "recorded t > 0",
        ),
        verify(
            "E2",
            "lemma: Lambda bound (printed)",
            "||Lambda_{s,t}||_op <= exp(int_s^t ||A||_op)",
            "max(||Lambda|| - exp(int||A||) - tol)",
            lambda_bound_excess(grid),
            0.0,  # tol: Richardson estimates of the RK4 Lambda and of the Simpson integral
            "true but loose",
        ),
        verify(
            "E2",
            "thm:Max Daniel (contractivity)",
            "d/dx b*_t <= f(kappa, t) I",
            "max(lambda_max(A_t) - f)",
            contractivity_excess(grid),
            1e-12,  # eigenvalues of an explicit symmetric matrix: round-off only
            desc,
        ),
        verify(
            "E2",
            "contractivity is an equality (Gaussian)",
            "lambda_max(A_t) = f(kappa, t), kappa = 1/lambda_max(Sigma)",
            "max |lambda_max(A_t) - f|",
            contractivity_gap(grid),
            1e-12,
        ),
        refute(
            "E2",
            "lemma:avg velocity bound, step ||A_t||_op <= f",
            "d/dx b* <= f I implies ||d/dx b*||_op <= f",
            "max(||A_t||_op - f)",
            avg_velocity_step_violation(grid),
            1e-9,
            "t = 0: A_0 = -I for every target, so ||A_0||_op = 1 > f(kappa, 0) = -1",
        ),
        refute(
            "E2",
            "lemma:avg velocity bound (printed)",
            "int_s^t ||A||_op <= log sqrt((k(1-t)^2+t^2)/(k(1-s)^2+s^2))",
            "max(violation - tol)",
            avg.worst.value,
            0.0,  # tol (inside the value): Richardson estimate of the Simpson integral
            f"violated at {avg.n_violated} of {avg.n_points} (s<t, kappa, z) points; "
            f"worst at {avg.worst.where}",
        ),
        verify(
            "E2",
            "corrected lemma (log norm)",
            "int_s^t mu_2(A) <= log sqrt((k(1-t)^2+t^2)/(k(1-s)^2+s^2))",
            "max(LHS - RHS - tol)",
            corrected_lemma_excess(grid),
            0.0,  # tol: Richardson estimate of the Simpson integral (an equality for Gaussians)
            "equality for Gaussian targets",
        ),
        verify(
            "E2",
            "corrected Lambda bound",
            "||Lambda_{s,t}||_op <= sqrt((k(1-t)^2+t^2)/(k(1-s)^2+s^2))",
            "max(||Lambda|| - weight - tol)",
            corrected_lambda_excess(grid),
            0.0,  # tol: Richardson estimate of the RK4 error of Lambda (an equality here)
            "equality for Gaussian targets",
        ),
    ]
