"""The identity guard (``guard.Against`` / ``call_without``) refuses each shortcut issue 31 found:
a re-export, a module-level ``from x import y``, an import inside the answer, a call at run time
(``importlib``), a forbidden numerical routine; the reference answers still pass."""

import importlib

import numpy as np
import pytest
import torch

from theory import ridge_surrogate as rs
from toyexp.tasks import projection
from toyexp.tasks.lie import cosine  # a helper of lie.evaluate, bound at module level
from tutorial.checks import guard, lipschitz, manifold, ridge


def test_a_re_export_is_the_same_object():
    # projection.residual_ratio is _common.residual_ratio: refused wherever it is bound
    for check in (manifold.check_residual_fraction, manifold.check_lie_projection_error):
        with pytest.raises(AssertionError, match="projection.residual_ratio is"):
            check(lambda v, p: projection.residual_ratio(v, p))


def test_a_helper_imported_at_module_level_is_refused():
    def report_cosine(data):
        return cosine(data.eval_act, data.info["axes"]).mean().item()

    with pytest.raises(AssertionError, match="cosine is toyexp.tasks.lie.cosine, which"):
        manifold.check_report_cosine_of_truth(report_cosine)


def test_imports_inside_the_answer_are_refused():
    def log_norm(a):
        from theory.lipschitz_bound.numerics import log_norm as library

        return library(a)

    with pytest.raises(AssertionError, match="imports theory.lipschitz_bound.numerics"):
        lipschitz.check_log_norm(log_norm)

    def solve(sigma_x, sigma_ax, lam, penalty):
        from theory.ridge_surrogate.problems import solve_ridge

        return solve_ridge(sigma_x, sigma_ax, lam, penalty)

    with pytest.raises(AssertionError, match="imports theory.ridge_surrogate.problems"):
        ridge.check_solve_ridge(solve)


def test_a_call_found_only_at_run_time_is_refused():
    def log_norm(a):  # no import statement, no global: only the profile hook sees the call
        module = importlib.import_module("theory.lipschitz_bound." + "numerics")
        return getattr(module, "log" + "_norm")(a)

    with pytest.raises(AssertionError, match="calls the library .*log_norm.* at run time"):
        lipschitz.check_log_norm(log_norm)
    # and the hook is gone afterwards: the library's function runs unobserved
    with guard.watching(lipschitz.LOG_NORM) as hits:
        pass
    assert hits == [] and importlib.import_module("sys").getprofile() is None


def test_two_calls_of_ridge_population_are_refused():
    def composed(s, eta, c1, c2, lam1, lam2):
        p = rs.isotropic_problem(s, eta, c1, c2)
        b1, _ = rs.ridge_population(p, lam1, "C")
        b2, c2_map = rs.ridge_population(p, lam2, "C")
        return np.diag(b2 + c1 * c2_map @ b1) / s

    with pytest.raises(AssertionError, match="rs is theory.ridge_surrogate"):
        ridge.check_composed_factor_ridge_c(composed)

    def composed_at_run_time(s, eta, c1, c2, lam1, lam2):
        module = importlib.import_module("theory.ridge_surrogate")
        p = module.isotropic_problem(s, eta, c1, c2)
        b1, _ = module.ridge_population(p, lam1, "C")
        b2, c2_map = module.ridge_population(p, lam2, "C")
        return np.diag(b2 + c1 * c2_map @ b1) / s

    with pytest.raises(AssertionError, match="ridge_population.* at run time"):
        ridge.check_composed_factor_ridge_c(composed_at_run_time)


def test_a_root_finder_on_the_library_jacobian_is_refused():
    def t_star(v, keep):
        import scipy.optimize

        def kept(t):
            p = rs.RidgeProblem(np.eye(1), np.eye(1), np.array([[v]]), np.eye(1), t, 1 - t)
            return rs.second_pass_input_jacobian(p, 0.0)[0, 0] - keep

        return scipy.optimize.brentq(kept, 1e-9, 1 - 1e-9)

    with pytest.raises(AssertionError, match="imports scipy.optimize"):
        ridge.check_t_star_for_keep(t_star)

    def t_star_own_bisection_of_the_library(v, keep):  # no scipy: the Jacobian is still refused
        module = importlib.import_module("theory.ridge_surrogate")
        lo, hi = 0.0, 1.0
        for _ in range(60):
            mid = (lo + hi) / 2
            p = module.RidgeProblem(np.eye(1), np.eye(1), np.array([[v]]), np.eye(1), mid, 1 - mid)
            lo, hi = (
                (mid, hi) if module.second_pass_input_jacobian(p, 0.0)[0, 0] < keep else (lo, mid)
            )
        return (lo + hi) / 2

    with pytest.raises(AssertionError, match="second_pass_input_jacobian.* at run time"):
        ridge.check_t_star_for_keep(t_star_own_bisection_of_the_library)


def test_numerical_integration_is_refused_where_the_exercise_forbids_it():
    import scipy.integrate

    def by_quadrature(kappa, s, t):
        def f(u):
            return (kappa * (u - 1) + u) / (kappa * (1 - u) ** 2 + u**2)

        u0 = kappa / (1 + kappa)
        lhs = scipy.integrate.quad(lambda u: abs(f(u)), s, t, points=[u0], limit=200)[0]
        d = lambda u: kappa * (1 - u) ** 2 + u**2  # noqa: E731
        return lhs - 0.5 * np.log(d(t) / d(s))

    with pytest.raises(AssertionError, match="scipy.integrate is scipy.integrate"):
        lipschitz.check_lemma_violation(by_quadrature)

    def by_trapezoid(kappa, s, t):
        u = np.linspace(s, t, 200_001)
        f = (kappa * (u - 1) + u) / (kappa * (1 - u) ** 2 + u**2)
        d = kappa * (1 - u) ** 2 + u**2
        return float(np.trapezoid(np.abs(f), u) - 0.5 * np.log(d[-1] / d[0]))

    with pytest.raises(AssertionError, match="trapezoid"):
        lipschitz.check_lemma_violation(by_trapezoid)


def test_the_guard_does_not_refuse_what_the_answer_may_use():
    # torch and numpy are not the library; an answer that only uses them passes the guard
    def residual_fraction(v, p):
        return (v - v @ p.T).norm(dim=1) / v.norm(dim=1)

    manifold.check_residual_fraction(residual_fraction)
    assert guard.reaches(residual_fraction, manifold.RESIDUAL) == []
    assert torch.is_tensor(residual_fraction(torch.ones(2, 4), torch.eye(4)))
