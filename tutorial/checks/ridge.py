"""Checks for the exercises of ``tutorial/05_ridge_surrogate.ipynb``.

Each check compares a student's function with the reference in :mod:`theory.ridge_surrogate` on
fixed random inputs and raises ``AssertionError`` with a hint when they disagree.
"""

from collections.abc import Callable

import numpy as np

from theory import ridge_surrogate as rs

from .guard import Against, call_without

#: what each check grades against (the answer may not reach it: ``guard.call_without``)
SOLVE = Against("theory.ridge_surrogate.solve_ridge", "theory.ridge_surrogate.ridge_population")
COMPOSED = Against(
    "theory.ridge_surrogate.ridge_population", "theory.ridge_surrogate.solve_ridge",
    "theory.ridge_surrogate.isotropic_closed_forms",
)  # fmt: skip
#: the Jacobian the answer is plugged into, and root finders run on it
KEEP = Against("theory.ridge_surrogate.second_pass_input_jacobian", forbid=("scipy.optimize.*",))


def check_solve_ridge(
    solve_ridge: Callable[[np.ndarray, np.ndarray, float, str], tuple[np.ndarray, np.ndarray]],
) -> None:
    """``solve_ridge(sigma_x, sigma_ax, lam, penalty)`` -> (B, C) from the normal equations."""
    rng = np.random.default_rng(0)
    for d in (1, 2, 3, 4):
        p = rs.random_problem(rng, d)
        sigma_x, sigma_ax = rs.population_moments(p)
        lam = float(rng.uniform(0.1, 2.0))
        for penalty in ("B", "C"):
            args = (sigma_x, sigma_ax, lam, penalty)
            b, c = call_without(solve_ridge, SOLVE, *args, what="solve_ridge")
            b_ref, c_ref = rs.solve_ridge(sigma_x, sigma_ax, lam, penalty)
            assert np.shape(b) == (d, d) and np.shape(c) == (d, d), "B and C are (d, d)"
            other = "C" if penalty == "B" else "B"
            b_o, c_o = rs.solve_ridge(sigma_x, sigma_ax, lam, other)
            hint = ""
            if np.allclose(b, b_o) and np.allclose(c, c_o):
                hint = f" That is the ridge-on-{other} solution: penalise the other block."
            assert np.allclose(b, b_ref, atol=1e-9) and np.allclose(c, c_ref, atol=1e-9), (
                f"d={d}, penalty={penalty}: wrong (B, C).{hint} The normal equations are "
                "Psi (Sigma_X + lam D) = Sigma_aX with D = diag(I, 0) (penalty B) or diag(0, I)."
            )


def check_composed_factor_ridge_c(composed_factor: Callable[..., np.ndarray]) -> None:
    """``composed_factor(s, eta, c1, c2, lam1, lam2)``: Phi_ii / s_i of the two-pass surrogate
    when *both* passes are fitted with the ridge penalty on C (first pass lam1, second lam2),
    isotropic case. Checked against a direct solve of the population normal equations."""
    rng = np.random.default_rng(1)
    for _ in range(30):
        s = rng.uniform(0.05, 5.0, 4)
        eta, c1, c2 = rng.uniform(0.05, 1.0, 3)
        lam1, lam2 = rng.uniform(0.0, 2.0, 2)
        p = rs.isotropic_problem(s, eta, c1, c2)
        b1, _ = rs.ridge_population(p, lam1, "C")
        b2, c2_map = rs.ridge_population(p, lam2, "C")
        want = np.diag(b2 + c1 * c2_map @ b1) / s
        args = (s, eta, c1, c2, lam1, lam2)
        got = np.asarray(call_without(composed_factor, COMPOSED, *args, what="composed_factor"))
        got = got.astype(float)
        paper = rs.isotropic_closed_forms(s, eta, c1, c2, lam1, lam2)["factor"]
        if np.allclose(got, paper, rtol=1e-6) and not np.allclose(got, want, rtol=1e-6):
            raise AssertionError(
                "that is the paper's surrogate (first pass with ridge on B); fit the first pass "
                "with the penalty on C"
            )
        assert np.shape(got) == np.shape(s), "return one factor per s_i"
        assert np.allclose(got, want, rtol=1e-8), (
            "not Phi_ii / s_i. With ridge on C, C = c1 eta^2 / (c1^2 eta^2 + c2^2 + lam) and "
            "B = (1 - c1 C) s in each direction; compose Phi = B2 + c1 C2 B1."
        )


def check_t_star_for_keep(t_star_for_keep: Callable[[float, float], float]) -> None:
    """``t_star_for_keep(v, keep)``: the t* in (0, 1) at which MIP's linear second pass
    (c1 = t*, c2 = 1 - t*, Sigma_z = I, lam2 = 0) keeps the fraction ``keep`` of a first-pass
    error along a direction in which a | o has variance ``v``. Checked with the library's
    second-pass Jacobian c1 C2."""
    for v, keep in ((1.0, 0.5), (1e-4, 0.1), (0.01, 0.9), (4.0, 0.99), (1e-3, 0.5)):
        t_star = float(call_without(t_star_for_keep, KEEP, v, keep, what="t_star_for_keep"))
        assert 0 < t_star < 1, f"t* must lie in (0, 1), got {t_star}"
        p = rs.RidgeProblem(
            theta=np.eye(1),
            sigma_o=np.eye(1),
            sigma_eta=np.array([[v]]),
            sigma_z=np.eye(1),
            c1=t_star,
            c2=1 - t_star,
        )
        kept = float(rs.second_pass_input_jacobian(p, 0.0)[0, 0])
        assert np.isclose(kept, keep, rtol=1e-6), (
            f"v={v:g}, keep={keep:g}: at t* = {t_star:.6g} the second pass keeps {kept:.6g} of "
            "the error. Solve t*^2 v / (t*^2 v + (1 - t*)^2) = keep for t*."
        )
