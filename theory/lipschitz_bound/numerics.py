"""Integration of the flow ODE and the numerics of the checks (claim E2).

Paper appendix ``app:theory``: the trajectory dx/dt = b*, the sensitivity ODE of the first Lemma
(dM/dt = A M + E, M_0 = 0) and the matrix ODE ``eq:Lambda ode`` (dLambda/dt = A Lambda,
Lambda_{s,s} = I) are integrated together by classical RK4 (:func:`integrate_flow`). Then: the
operator, Frobenius and logarithmic norms; cumulative Simpson integrals; the Richardson tolerance
of an O(h^4) result from runs with N and N/2 steps (every numeric check compares an error with
it); and :func:`bound_terms`, which evaluates the theorem's bounds and the representation Lemma
``M_t = int_0^t Lambda_{s,t} E_s ds`` on one solution.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass

import numpy as np
import scipy.integrate

# ``jac(x, t)`` -> b (B, d), A = d/dx b (B, d, d), E = d/do b (B, d, k).
Jacobian = Callable[[np.ndarray, float], tuple[np.ndarray, np.ndarray, np.ndarray]]


@dataclass(frozen=True)
class FlowSolution:
    """RK4 solution on the grid t_k = k/N.

    x (N+1, B, d) trajectory, m (N+1, B, d, k) sensitivity M_t, a (N+1, B, d, d) and
    e (N+1, B, d, k) the field Jacobians at the nodes; lam (J, R, B, d, d) holds Lambda_{s_j, t_r}
    for start nodes ``starts`` (J,) and recorded nodes ``records`` (R,), NaN where s_j > t_r.
    """

    t: np.ndarray
    x: np.ndarray
    m: np.ndarray
    a: np.ndarray
    e: np.ndarray
    starts: np.ndarray
    records: np.ndarray
    lam: np.ndarray


def integrate_flow(
    jac: Jacobian,
    z: np.ndarray,
    d_o: int,
    n_steps: int,
    lambda_every: int,
    record_every: int,
) -> FlowSolution:
    """Integrate dx/dt = b, dM/dt = A M + E (M_0 = 0) and dLambda/dt = A Lambda from each start
    node s_j = j * lambda_every / N (Lambda = I there) with classical RK4 (global error O(h^4)).

    ``jac(x, t)`` returns b (B, d), A (B, d, d), E (B, d, k). The Lambda's use the same stage
    points as the trajectory, so Lambda_{s,t} is the RK4 derivative of the numerical Phi_{s,t}.
    """
    bsz, d = z.shape
    h = 1.0 / n_steps
    t_grid = np.linspace(0.0, 1.0, n_steps + 1)
    starts = np.arange(0, n_steps + 1, lambda_every)
    records = np.arange(0, n_steps + 1, record_every)
    eye = np.broadcast_to(np.eye(d), (len(starts), bsz, d, d))
    xs = np.empty((n_steps + 1, bsz, d))
    ms = np.empty((n_steps + 1, bsz, d, d_o))
    as_ = np.empty((n_steps + 1, bsz, d, d))
    es = np.empty((n_steps + 1, bsz, d, d_o))
    lam_rec = np.full((len(starts), len(records), bsz, d, d), np.nan)
    x, m, lam = z.copy(), np.zeros((bsz, d, d_o)), eye.copy()
    started = np.zeros(len(starts), bool)

    def deriv(t, x, m, lam):
        b, a, e = jac(x, t)
        return b, np.einsum("bij,bjk->bik", a, m) + e, np.einsum("bij,sbjk->sbik", a, lam), a, e

    for k in range(n_steps + 1):
        t = t_grid[k]
        newly = starts == k
        lam[newly] = np.eye(d)
        started |= newly
        k1 = deriv(t, x, m, lam)
        xs[k], ms[k], as_[k], es[k] = x, m, k1[3], k1[4]
        if k % record_every == 0:
            r = k // record_every
            lam_rec[started, r] = lam[started]
        if k == n_steps:
            break
        k2 = deriv(t + h / 2, x + h / 2 * k1[0], m + h / 2 * k1[1], lam + h / 2 * k1[2])
        k3 = deriv(t + h / 2, x + h / 2 * k2[0], m + h / 2 * k2[1], lam + h / 2 * k2[2])
        k4 = deriv(t + h, x + h * k3[0], m + h * k3[1], lam + h * k3[2])
        x = x + h / 6 * (k1[0] + 2 * k2[0] + 2 * k3[0] + k4[0])
        m = m + h / 6 * (k1[1] + 2 * k2[1] + 2 * k3[1] + k4[1])
        lam = lam + h / 6 * (k1[2] + 2 * k2[2] + 2 * k3[2] + k4[2])
    return FlowSolution(t_grid, xs, ms, as_, es, starts, records, lam_rec)


def op_norm(x: np.ndarray) -> np.ndarray:
    """Largest singular value over the last two axes."""
    return np.linalg.svd(x, compute_uv=False)[..., 0]


def fro_norm(x: np.ndarray) -> np.ndarray:
    """Frobenius norm over the last two axes."""
    return np.sqrt((x**2).sum(axis=(-2, -1)))


def log_norm(a: np.ndarray) -> np.ndarray:
    """Logarithmic norm mu_2(A) = lambda_max((A + A^T)/2) over the last two axes."""
    return np.linalg.eigvalsh((a + np.swapaxes(a, -1, -2)) / 2)[..., -1]


NORMS = {"op": op_norm, "fro": fro_norm}


def cumulative(y: np.ndarray, dx: float) -> np.ndarray:
    """int_0^{t} y ds at the even nodes t = 0, 2dx, 4dx, ... (composite Simpson, O(dx^4)).

    y has an odd number of nodes along axis 0; the result has (len(y) + 1) / 2.
    """
    pieces = dx / 3 * (y[0:-2:2] + 4 * y[1:-1:2] + y[2::2])
    return np.concatenate([np.zeros_like(y[:1]), np.cumsum(pieces, axis=0)])


def _norm(x: np.ndarray, n_axes: int) -> np.ndarray:
    """Euclidean/Frobenius norm over the last ``n_axes`` axes (absolute value for 0)."""
    return np.abs(x) if n_axes == 0 else np.sqrt((x**2).sum(axis=tuple(range(-n_axes, 0))))


def richardson_tol(fine: np.ndarray, coarse: np.ndarray, n_axes: int = 0) -> np.ndarray:
    """Tolerance for an O(h^4) result from its values with N (``fine``) and N/2 (``coarse``) steps.

    The error of the fine result is about ||fine - coarse||/15; ten times that covers a
    not-yet-asymptotic regime (or an O(h^3) one), and 1e-10 (1 + ||fine||) covers round-off.
    Norms are taken over the last ``n_axes`` axes (vectors and matrices are compared as a whole,
    since single components of a Richardson difference can vanish by accident).
    """
    return 10 * _norm(fine - coarse, n_axes) / 15 + 1e-10 * (1 + _norm(fine, n_axes))


# The metric of every row that compares an error with :func:`richardson_tol`.
ERROR_OVER_TOL = "max err / (10 x Richardson est. + 1e-10)"


def error_over_tol(
    fine: np.ndarray, coarse: np.ndarray, exact: np.ndarray, n_axes: int = 0
) -> float:
    """max ||fine - exact|| / richardson_tol(fine, coarse): <= 1 means agreement."""
    return float((_norm(fine - exact, n_axes) / richardson_tol(fine, coarse, n_axes)).max())


@dataclass(frozen=True)
class BoundTerms:
    """Everything the checks compare, from one :class:`FlowSolution`.

    Bound and norm arrays are at the even nodes t = 0, 2h, ... (shape (N/2 + 1, B)); ``m_exact``
    and ``x_exact`` at every node; ``repr_int`` (R, B, d, k) is int_0^t Lambda_{s,t} E_s ds at the
    recorded nodes (Simpson over the Lambda start nodes).
    """

    sol: FlowSolution
    m_exact: np.ndarray
    x_exact: np.ndarray
    kappa: np.ndarray
    bound_t: dict[str, np.ndarray]
    true_t: dict[str, np.ndarray]
    int_e: dict[str, np.ndarray]
    sup_e: dict[str, np.ndarray]
    repr_int: np.ndarray


def bound_terms(
    sol: FlowSolution, kappa: np.ndarray, x_exact: np.ndarray, m_exact: np.ndarray
) -> BoundTerms:
    """Evaluate the theorem's bounds and the representation lemma on a solution."""
    h = sol.t[1] - sol.t[0]
    t = sol.t[:, None]
    t_even = sol.t[::2, None]
    bound_t, true_t, int_e, sup_e = {}, {}, {}, {}
    for name, norm in NORMS.items():
        ne = norm(sol.e)  # (N+1, B)
        if np.all(kappa > 0):
            inner = cumulative(ne / np.sqrt(kappa * (1 - t) ** 2 + t**2), h)
            bound_t[name] = np.sqrt(kappa * (1 - t_even) ** 2 + t_even**2) * inner
        else:  # not log-concave: the theorem says nothing
            bound_t[name] = np.full((len(t_even), len(kappa)), np.nan)
        true_t[name] = norm(m_exact[::2])
        int_e[name] = cumulative(ne, h)[-1]
        sup_e[name] = ne.max(axis=0)
    hs = h * (sol.starts[1] - sol.starts[0])
    e_starts = sol.e[sol.starts]  # (J, B, d, k)
    repr_int = np.zeros((len(sol.records),) + m_exact.shape[1:])
    for r, node in enumerate(sol.records):
        j_max = np.searchsorted(sol.starts, node, side="right")
        if j_max >= 3:
            integrand = np.einsum("jbil,jblk->jbik", sol.lam[:j_max, r], e_starts[:j_max])
            repr_int[r] = scipy.integrate.simpson(integrand, dx=hs, axis=0)
    return BoundTerms(sol, m_exact, x_exact, kappa, bound_t, true_t, int_e, sup_e, repr_int)


def flow_error(fine: BoundTerms, coarse: BoundTerms) -> float:
    """:func:`error_over_tol` of the N-step trajectory (against the exact one) at the N/2 nodes."""
    return error_over_tol(fine.sol.x[::2], coarse.sol.x, fine.x_exact[::2], 1)


def sensitivity_error(fine: BoundTerms, coarse: BoundTerms) -> float:
    """:func:`error_over_tol` of the N-step M_t (against the exact d/do Phi_{0,t}) at the N/2
    nodes: the check of the sensitivity ODE dM/dt = A_t M_t + E_t, M_0 = 0."""
    return error_over_tol(fine.sol.m[::2], coarse.sol.m, fine.m_exact[::2], 2)
