"""Checks for the exercises of ``tutorial/05_ridge_surrogate.ipynb``.

Each check compares a student's function with the reference in :mod:`theory.ridge_surrogate` on
fixed random inputs and raises ``AssertionError`` with a hint when they disagree.
"""

from collections.abc import Callable

import numpy as np

from theory import ridge_surrogate as rs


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
            b, c = solve_ridge(sigma_x, sigma_ax, lam, penalty)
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


def check_composed_factor(composed_factor: Callable[..., np.ndarray]) -> None:
    """``composed_factor(s, eta, c1, c2, lam1, lam2)``: Phi_ii / s_i of the paper's surrogate."""
    rng = np.random.default_rng(1)
    for _ in range(30):
        s = rng.uniform(0.05, 5.0, 6)
        eta, c1, c2 = rng.uniform(0.05, 1.0, 3)
        lam1, lam2 = rng.uniform(0.0, 2.0, 2)
        got = np.asarray(composed_factor(s, eta, c1, c2, lam1, lam2), float)
        want = rs.isotropic_closed_forms(s, eta, c1, c2, lam1, lam2)["factor"]
        assert np.allclose(got, want, rtol=1e-9), (
            "Phi = B2 + c1 C2 B1 with (B1, C1) ridge on B (lambda1) and (B2, C2) ridge on C "
            "(lambda2); the factor is Phi_ii / s_i. Check the c1 in front of C2 B1."
        )


def check_second_pass_jacobian(second_pass_jacobian: Callable[..., np.ndarray]) -> None:
    """``second_pass_jacobian(sigma_eta, sigma_z, c1, c2, lam2)``: c1 C2, the response of the
    second pass to an error in its action input (any covariances)."""
    rng = np.random.default_rng(2)
    for d in (1, 2, 3, 5):
        p = rs.random_problem(rng, d)
        lam2 = float(rng.uniform(0.0, 1.0))
        got = np.asarray(second_pass_jacobian(p.sigma_eta, p.sigma_z, p.c1, p.c2, lam2), float)
        want = rs.second_pass_input_jacobian(p, lam2)
        assert np.allclose(got, want, atol=1e-10), (
            f"d={d}: wrong c1 C2. C2 minimises the ridge-on-C objective; its closed form does not "
            "involve Theta* or Sigma_o. Did you include the factor c1?"
        )
