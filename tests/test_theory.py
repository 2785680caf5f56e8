"""The paper's theory, verified: claims R1, R2 (ridge surrogate) and E2 (Lipschitz bound).

Symbolic checks must simplify to exactly 0. Numeric checks compare with the tolerance written
beside them (round-off from condition numbers, RK4/Simpson errors from Richardson estimates, Monte
Carlo errors from the n^-1/2 CLT spread). A printed statement found false is asserted to be
violated by its counterexample, and the corrected statement is asserted to hold. Negative
controls show that the checks can fail: a deliberately wrong formula is rejected.
"""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
import sympy as sp

from theory import lipschitz_bound as lb
from theory import ridge_surrogate as rs
from theory.__main__ import main, parse_args
from theory.check_table import FALSE_AS_PRINTED, PASS, CheckResult

REPO = Path(__file__).resolve().parents[1]


def row(rows: list[CheckResult], name: str) -> CheckResult:
    matches = [r for r in rows if r.name == name]
    assert len(matches) == 1, f"no unique row {name!r}"
    return matches[0]


def assert_holds(r: CheckResult) -> None:
    """A correct statement: its measured figure is within its tolerance."""
    assert r.status == PASS, f"{r.name}: {r.metric} = {r.value:.3g} vs tol {r.tol:.3g}; {r.detail}"


def assert_false_as_printed(r: CheckResult) -> None:
    """A false statement: the counterexample violates it by more than the tolerance."""
    assert r.status == FALSE_AS_PRINTED and r.value > r.tol, f"{r.name}: {r.value} <= {r.tol}"


# ------------------------------------------------------------------------------------------------
# R1, R2: the ridge surrogate
# ------------------------------------------------------------------------------------------------


@pytest.mark.parametrize("name", list(rs.symbolic_residuals()))
def test_ridge_printed_formula_exact(name: str) -> None:
    # Exact: derived-minus-printed simplifies to 0 (normal equations, (i), (ii), B, C, rho_i,
    # Phi, its shrink factor, the special cases).
    assert rs.is_zero(rs.symbolic_residuals()[name]), name


def test_ridge_r2_signed_forms_exact() -> None:
    forms = rs.symbolic_r2_forms()
    for name, expr in forms.items():
        assert rs.is_zero(expr), name
    # The forms they are compared with are manifestly signed: D1 - c2^2 is a polynomial with
    # positive coefficients in positive symbols, so 1 - factor >= 0 and d factor/ds <= 0.
    d1_minus = rs.LAM1 * rs.C1**2 * rs.S**2 + rs.LAM1 * (rs.C1**2 * rs.ETA**2 + rs.C2**2)
    d1_minus += rs.C1**2 * rs.ETA**2
    coeffs = sp.Poly(sp.expand(d1_minus), rs.LAM1, rs.C1, rs.S, rs.ETA, rs.C2).coeffs()
    assert all(c > 0 for c in coeffs)


def test_ridge_general_block_formulas() -> None:
    # Tolerance 1e3 eps cond(system) per instance: double-precision solves lose ~log10(cond)
    # digits (see general_checks).
    for r in rs.general_checks(np.random.default_rng(1), n_random=15):
        assert_holds(r)


def test_ridge_isotropic_closed_forms_vs_solve() -> None:
    # Tolerance 1e-12: a well-conditioned 8 x 8 solve, round-off only.
    assert_holds(rs.isotropic_numeric_check())


def test_ridge_monte_carlo_converges_at_root_n() -> None:
    # z-score <= 5: entry errors are ~N(0, sd^2/n) (CLT); slope within 0.2 of -1/2.
    results, rows = rs.monte_carlo_checks(np.random.default_rng(2), rs.QUICK.mc_sizes, False)
    for r in results:
        assert_holds(r)
    assert len(rows) == 2 * 2 * len(rs.QUICK.mc_sizes)


def test_ridge_monte_carlo_rejects_a_wrong_formula() -> None:
    # Negative control: rho_i with the (1 + lambda) factor dropped (a plausible misprint) is
    # rejected at n = 1e5 (z-score > 5), because its error does not shrink with n.
    eta, c1, c2, lam = 0.4, 0.9, 0.3, 0.5
    s = rs.ISO_S
    p = rs.isotropic_problem(s, eta, c1, c2)
    sxx, sax, x0, a0 = rs.sample_moments(p, 100_000, np.random.default_rng(4))
    b_hat, _ = rs.solve_ridge(sxx, sax, lam, "B")
    sd = rs.influence_sd(p, lam, "B", x0, a0)[:, : p.d] / np.sqrt(100_000)
    right = np.diag(rs.isotropic_closed_forms(s, eta, c1, c2, lam, 0.0)["B1"])
    wrong = np.diag(c2**2 * s / (lam * c1**2 * s**2 + c1**2 * eta**2 + c2**2))
    assert (np.abs(b_hat - right) / sd).max() < 5 < (np.abs(b_hat - wrong) / sd).max()


def test_ridge_r2_grid() -> None:
    # Tolerances are 4-20 eps: round-off of O(1) rational expressions.
    for r in rs.r2_grid_checks(np.random.default_rng(5), draws=300):
        assert_holds(r)


def test_ridge_projection_behaviour() -> None:
    # Inside the setup the second pass answers an error by a scalar (not a projection); with
    # action noise along a subspace M it is gamma P_M (projection-like). Tolerance 1e-12:
    # round-off of well-conditioned solves.
    for r in rs.projection_checks(np.random.default_rng(6), n_random=5):
        assert_holds(r)
    demo = rs.off_subspace_demo(0.4, 0.9, 0.1, 0.01, np.array([0.6, 0.8]))
    assert abs(demo["noise along M"][1]) < 1e-12 < abs(demo["isotropic noise"][1])


def test_ridge_faithfulness_to_mip() -> None:
    rows = rs.faithfulness_checks(np.random.default_rng(7))
    assert_holds(row(rows, "faithful first pass: factor constant in s_i"))
    assert_holds(row(rows, "faithful first pass, lambda1=0: Phi = Theta*"))
    # The paper's surrogate is biased at lambda1 = 0 (factor < 1), the faithful one is not.
    assert row(rows, "paper surrogate, lambda1=0: factor").value < 0.9


# ------------------------------------------------------------------------------------------------
# E2: the Lipschitz bound
# ------------------------------------------------------------------------------------------------


@pytest.mark.parametrize("name", list(lb.symbolic_residuals()))
def test_lipschitz_symbolic_exact(name: str) -> None:
    # Exact: the scalar Gaussian field derived by integration, the flow map, the contractivity
    # equality, the Hoelder step (minimiser and value for every kappa > 0), the tight bound.
    assert sp.simplify(lb.symbolic_residuals()[name]) == 0, name


def test_avg_velocity_lemma_false_exactly() -> None:
    # The printed lemma:avg velocity bound is violated by exactly log(1+kappa)/2 at
    # (s, t) = (0, kappa/(1+kappa)) and by log(1+kappa) at (0, 1) (scalar Gaussian).
    forms = lb.symbolic_lemma_counterexamples()
    mid, end = forms.values()
    assert sp.simplify(mid - sp.log(1 + lb.KAP) / 2) == 0
    assert sp.simplify(end - sp.log(1 + lb.KAP)) == 0
    for r in lb.symbolic_checks():
        if r.status == FALSE_AS_PRINTED:
            assert_false_as_printed(r)
        else:
            assert_holds(r)


def test_field_formulas_against_autograd() -> None:
    # Tolerance 1e-9 relative: both sides are closed forms; round-off only.
    targets = lb.make_targets(np.random.default_rng(8))
    for r in lb.autograd_checks(targets, n_points=3, rng=np.random.default_rng(9)):
        assert_holds(r)


@pytest.fixture(scope="module")
def gaussian_grid() -> tuple[list[CheckResult], list[dict[str, object]]]:
    rng = np.random.default_rng(10)
    targets = lb.make_targets(rng)
    rows, tight, _ = lb.gaussian_grid_checks(targets, lb.QUICK, rng, progress=False)
    return rows, tight


CORRECT_ON_GRID = [
    # Tolerance: 10 x the Richardson estimate of the RK4 (O(h^4)) error + 1e-10 round-off.
    "flow map: RK4 vs exact",
    "Lemma (sensitivity ODE)",
    "Lambda_{s,t} = d/dx Phi_{s,t}",
    "Lemma M_t = int Lambda_{s,t} E_s ds",
    # Tolerance: Richardson estimates of RK4 and Simpson errors (inside the value).
    "lemma: Lambda bound (printed)",
    "corrected lemma (log norm)",
    "corrected Lambda bound",
    "thm:lipschitz, every t (op, fro)",
    "thm:lipschitz is tight (constant isotropic Sigma)",
    # Not tight (ratio >= 1.07 on the grid): quadrature error cannot flip them.
    "eq:holder (t = 1 form)",
    "thm:informal",
    # Tolerance 1e-12: eigenvalues of an explicit symmetric matrix.
    "thm:Max Daniel (contractivity)",
    "contractivity is an equality (Gaussian)",
]


@pytest.mark.parametrize("name", CORRECT_ON_GRID)
def test_gaussian_grid_correct_statements(gaussian_grid, name: str) -> None:
    assert_holds(row(gaussian_grid[0], name))


def test_avg_velocity_lemma_false_on_grid_and_corrected_holds(gaussian_grid) -> None:
    rows = gaussian_grid[0]
    # ||A_t||_op <= f fails (A_0 = -I, f(kappa, 0) = -1), and so does the integrated lemma at
    # many (s, t), beyond its quadrature error ...
    assert_false_as_printed(row(rows, "lemma:avg velocity bound, step ||A_t||_op <= f"))
    assert row(rows, "lemma:avg velocity bound, step ||A_t||_op <= f").value >= 2.0 - 1e-9
    assert_false_as_printed(row(rows, "lemma:avg velocity bound (printed)"))
    # ... while the log-norm version and the theorem built on it hold.
    assert_holds(row(rows, "corrected lemma (log norm)"))
    assert_holds(row(rows, "corrected Lambda bound"))
    assert_holds(row(rows, "thm:lipschitz, every t (op, fro)"))


def test_tightness_of_the_bounds(gaussian_grid) -> None:
    tight = [r for r in gaussian_grid[1] if r["norm"] == "op"]
    iso = [r for r in tight if r["target"] == "scalar/linear/constant"]
    # Exactly tight for constant isotropic covariance (the ratio's error is the quadrature's).
    assert max(abs(r["time_weighted_ratio"] - 1) for r in iso) < 1e-6
    # Every bound is >= the truth everywhere, and the informal one is loosest.
    for r in tight:
        assert 1 - 1e-6 <= r["time_weighted_ratio"] <= r["holder_ratio"] <= r["informal_ratio"]
    # As variance -> 0 the informal ratio grows like sqrt(kappa)/2 (exact quadrature).
    sa = lb.scalar_tightness(np.array([1e4, 1e6]))
    assert np.allclose(sa["informal_ratio"] / (np.sqrt([1e4, 1e6]) / 2), 1, rtol=0.02)


def test_holder_step_dense_grid() -> None:
    # Tolerance 1e-6: the grid maximum misses the true one by <= (1+k)(2.5e-6)^2 relative.
    assert_holds(lb.holder_grid_check())


def test_negative_controls_lipschitz() -> None:
    # Without the time weight, ||M_1|| <= int ||E_s|| fails for a scalar Gaussian at kappa = 1
    # (true = 1, int_0^1 E_s ds = 0.785...), and the contractivity bound with 2 kappa in place
    # of kappa fails: both checks can fail.
    sa = lb.scalar_tightness(np.array([1.0]))
    assert sa["holder_ratio"][0] / lb.holder_constant(1.0) < 1
    t = np.linspace(0.05, 0.95, 19)
    assert (lb.contraction_rate(1.0, t) > lb.contraction_rate(2.0, t)).all()


def test_mixture_targets() -> None:
    # Non-Gaussian kappa-log-concave targets: contractivity (round-off tolerance), the
    # sensitivity ODE against the exact 1-D monotone map (Richardson), the theorem's forms.
    rows, _ = lb.mixture_checks(np.random.default_rng(11), lb.QUICK, progress=False)
    for r in rows:
        assert_holds(r)


def test_bimodal_flow_map_sharper_than_its_field() -> None:
    rows, data = lb.bimodal_study(lb.QUICK, progress=False)
    assert_holds(row(rows, "sensitivity ODE vs exact (bimodal)"))
    # kappa <= 0: at the split (z = 0) |dPhi/do| exceeds int |db*/do| by more than 100x, which
    # no kappa-log-concave target with the same field integral could do (factor sqrt(1+1/k)).
    assert row(rows, "bimodal: max |dPhi/do| / int |db*/do|").value > 100
    assert data["ratio"][len(data["z"]) // 2] == data["ratio"].max()


# ------------------------------------------------------------------------------------------------
# CLI
# ------------------------------------------------------------------------------------------------


def test_cli_ridge_part_writes_results(tmp_path: Path) -> None:
    argv = ["--quick", "--part", "ridge", "--out", str(tmp_path), "--quiet"]
    assert main(argv) == 0
    for name in ("checks.csv", "ridge_monte_carlo.csv", "ridge_shrink_factor.png"):
        assert (tmp_path / "quick" / name).stat().st_size > 0
    # run.txt records how the results beside it were made.
    run = (tmp_path / "quick" / "run.txt").read_text().splitlines()
    assert run[0] == "python -m theory " + " ".join(argv)
    assert run[1].startswith("git commit ") and run[2] == "seed 0"
    assert run[3].startswith("wall time ")


def test_cli_default_run_cannot_write_committed_results() -> None:
    # The committed theory/results change only through an explicit --out theory/results; a
    # default run (full or --quick) writes below the untracked outputs/.
    committed = (REPO / "theory" / "results").resolve()
    for argv in ([], ["--quick"], ["--part", "lipschitz"]):
        out = parse_args(argv).out
        assert out.parts[0] == "outputs", out
        assert not (REPO / out).resolve().is_relative_to(committed), out
    assert "outputs/" in (REPO / ".gitignore").read_text().split()


def test_cli_rejects_bad_part() -> None:
    proc = subprocess.run(
        [sys.executable, "-m", "theory", "--part", "nope"], cwd=REPO, capture_output=True, text=True
    )
    assert proc.returncode == 2
    assert "invalid choice" in proc.stderr and "ridge" in proc.stderr
