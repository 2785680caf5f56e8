"""The R1 and R2 checks of the ridge surrogate, one function per group of statements.

Paper appendix ``app:reg``. R1: every printed closed form -- exactly in the isotropic case
(:func:`symbolic_checks`), to round-off for random SPD covariances (:func:`general_checks`,
:func:`isotropic_numeric_check`) and against sample fits (:func:`monte_carlo_checks`). R2: the
composed map is a spectral shrinker whose factors (``eq:phi shrink``) lie in (0, 1] and decrease
with s_i (:func:`r2_grid_checks`); "the map lacks any projection-like behavior", inside the setup
and with action noise along a subspace M (:func:`projection_checks`); and how the paper's first
stage differs from MIP's first pass (:func:`faithfulness_checks`). :func:`run_checks` runs them
all in the order of ``python -m theory``.
"""

from __future__ import annotations

from dataclasses import dataclass, replace

import numpy as np
from tqdm.auto import tqdm

from theory.check_table import CheckResult, info, verify
from theory.ridge_surrogate.monte_carlo import (
    MonteCarloRow,
    convergence_slope,
    monte_carlo,
)
from theory.ridge_surrogate.problems import (
    composed_map,
    faithful_composed_map,
    isotropic_closed_forms,
    isotropic_problem,
    off_subspace_demo,
    paper_blocks,
    paper_ridge_b,
    paper_ridge_c,
    population_moments,
    random_problem,
    ridge_c_closed_form,
    ridge_population,
    second_pass_input_jacobian,
    shrink_factor_curves,
    solve_ridge,
)
from theory.ridge_surrogate.symbolic import is_zero, symbolic_r2_forms, symbolic_residuals


@dataclass(frozen=True)
class RidgeConfig:
    """Sizes of the ridge checks (the CLI default; tests pass smaller ones)."""

    n_random: int = 40
    mc_sizes: tuple[int, ...] = (1_000, 10_000, 100_000, 1_000_000)
    grid_draws: int = 2_000


# The sizes of tests/test_theory.py and `python -m theory --quick`.
QUICK = RidgeConfig(n_random=15, mc_sizes=(1_000, 10_000, 100_000), grid_draws=500)


def _relative(x: np.ndarray, y: np.ndarray) -> float:
    return float(np.abs(x - y).max() / max(np.abs(y).max(), 1e-300))


def symbolic_checks(progress: bool = False) -> list[CheckResult]:
    """Exact rows: every printed isotropic formula and special case, and R2's signed forms."""
    exact = [("R1", k, v) for k, v in symbolic_residuals().items()]
    exact += [("R2", k, v) for k, v in symbolic_r2_forms().items()]
    results = []
    for claim, name, expr in tqdm(exact, desc="ridge sympy", disable=not progress, leave=False):
        nonzero = 0.0 if is_zero(expr) else 1.0
        results.append(
            verify(
                claim, f"sympy: {name}", name, "nonzero residual", nonzero, 0.0, "exact simplify"
            )
        )
    return results


GENERAL_LABELS = {
    "blocks": "second-moment blocks Sigma_11..Sigma_a2 vs generative model",
    "ridge B (i)(ii)": "ridge on B: B = (i)(ii), C = [Sigma_a1 - B(Sigma_11+lam)]Sigma_21^-1",
    "ridge B simplified": "ridge on B: simplified (i) = c2^2/c1 Sigma_z and (ii)",
    "ridge C blocks": "ridge on C: C = (i)(ii), B = (Sigma_a1 - C Sigma_21)Sigma_11^-1",
    "ridge C general C": "ridge on C: C = c1 Sigma_eta(c1^2 Sigma_eta + c2^2 Sigma_z + lam)^-1",
}


def general_checks(rng: np.random.Generator, n_random: int) -> list[CheckResult]:
    """The printed block formulas against a direct solve, random SPD covariances, d = 2..6."""
    errs = dict.fromkeys(GENERAL_LABELS, 0.0)
    worst_tol = 0.0
    for k in range(n_random):
        d = 2 + k % 5
        p = random_problem(rng, d)
        lam = float(rng.uniform(0.05, 2.0))
        sigma_x, sigma_ax = population_moments(p)
        bl = paper_blocks(p)
        # Double-precision solves lose about log10(cond) digits, so 1e3 eps cond bounds the
        # round-off of every expression here with a wide margin.
        cond = max(np.linalg.cond(sigma_x), np.linalg.cond(bl["S21"]), np.linalg.cond(p.sigma_o))
        tol = 1e3 * np.finfo(float).eps * cond
        worst_tol = max(worst_tol, tol)
        model = {
            "S11": sigma_x[:d, :d],
            "S12": sigma_x[:d, d:],
            "S21": sigma_x[d:, :d],
            "S22": sigma_x[d:, d:],
            "Sa1": sigma_ax[:, :d],
            "Sa2": sigma_ax[:, d:],
        }
        b_num, c_num = solve_ridge(sigma_x, sigma_ax, lam, "B")
        b_cn, c_cn = solve_ridge(sigma_x, sigma_ax, lam, "C")
        pairs = {
            "blocks": [(bl[key], model[key]) for key in bl],
            "ridge B (i)(ii)": list(zip(paper_ridge_b(p, lam, False), (b_num, c_num), strict=True)),
            "ridge B simplified": list(
                zip(paper_ridge_b(p, lam, True), (b_num, c_num), strict=True)
            ),
            "ridge C blocks": list(zip(paper_ridge_c(p, lam), (b_cn, c_cn), strict=True)),
            "ridge C general C": list(zip(ridge_c_closed_form(p, lam), (b_cn, c_cn), strict=True)),
        }
        for key, items in pairs.items():
            errs[key] = max(errs[key], max(_relative(x, y) for x, y in items) / tol)
    detail = f"{n_random} random SPD instances; largest tolerance {worst_tol:.1e}"
    return [
        verify(
            "R1",
            f"general d=2..6: {key}",
            GENERAL_LABELS[key],
            "max rel err / (1e3 eps cond)",
            e,
            1.0,
            detail,
        )
        for key, e in errs.items()
    ]


# The isotropic example of the checks and figures: MIP's t* = 0.9 gives c1 = 0.9, c2 = 0.1.
ISO_S = np.array([0.3, 0.8, 1.5, 3.0])
ISO = {"eta": 0.4, "c1": 0.9, "c2": 0.1, "lam1": 0.5, "lam2": 0.01}


def isotropic_numeric_check() -> CheckResult:
    """The isotropic closed forms against a direct solve (independent of the sympy reduction)."""
    eta, c1, c2, lam1, lam2 = (ISO[k] for k in ("eta", "c1", "c2", "lam1", "lam2"))
    p = isotropic_problem(ISO_S, eta, c1, c2)
    cf = isotropic_closed_forms(ISO_S, eta, c1, c2, lam1, lam2)
    b1, cc1 = ridge_population(p, lam1, "B")
    b2, cc2 = ridge_population(p, lam2, "C")
    phi = composed_map(p, lam1, lam2)
    got = (b1, cc1, b2, cc2, phi)
    want = (cf["B1"], cf["C1"], cf["B2"], cf["C2"], cf["Phi"])
    err = max(_relative(g, np.diag(w)) for g, w in zip(got, want, strict=True))
    # A well-conditioned 8 x 8 solve: round-off is a few eps; 1e-12 leaves a wide margin.
    return verify(
        "R1",
        "isotropic d=4: closed forms vs solve",
        "B1, C1, B2, C2, Phi (isotropic)",
        "max rel err",
        err,
        1e-12,
    )


def monte_carlo_checks(
    rng: np.random.Generator, sizes: tuple[int, ...], progress: bool
) -> tuple[list[CheckResult], list[MonteCarloRow]]:
    """Checks that sample fits of both ridge regressions converge to the closed forms (n^-1/2)."""
    eta, c1, c2 = ISO["eta"], ISO["c1"], ISO["c2"]
    rows: list[MonteCarloRow] = []
    problems = (
        ("general d=3", random_problem(rng, 3)),
        ("isotropic d=4", isotropic_problem(ISO_S, eta, c1, c2)),
    )
    for name, p in problems:
        rows += monte_carlo(p, name, 0.5, sizes, rng, progress)
    max_z = max(r.max_z for r in rows)
    slopes = [
        convergence_slope([r for r in rows if r.problem == name and r.penalty == pen])
        for name, _ in problems
        for pen in ("B", "C")
    ]
    sizes_txt = ", ".join(f"{n:.0e}" for n in sizes)
    return [
        # Each entry error is ~ N(0, sd^2/n) to first order (CLT on the exact identity in
        # influence_sd); |N(0,1)| > 5 has probability 5.7e-7, so over the <= 4 x 24 entries a
        # z-score above 5 signals a wrong closed form, not bad luck. A wrong formula makes the
        # z-score grow like sqrt(n).
        verify(
            "R1",
            "Monte Carlo fit -> closed forms",
            "sample ridge fits converge to the population closed forms",
            "max |err|/(sd/sqrt(n))",
            max_z,
            5.0,
            f"n = {sizes_txt}; both penalties; general and isotropic",
        ),
        # The max of ~20 |Gaussian| errors fluctuates by a factor ~1.5 between sample sizes: a
        # slope error of about log(1.5^2)/log(n_max/n_min), < 0.2 over two decades or more.
        verify(
            "R1",
            "Monte Carlo rate n^-1/2",
            "fitted-minus-population error shrinks like n^-1/2",
            "max |slope + 0.5|",
            max(abs(sl + 0.5) for sl in slopes),
            0.2,
            "slopes " + ", ".join(f"{sl:.2f}" for sl in slopes),
        ),
    ], rows


def r2_grid_checks(rng: np.random.Generator, draws: int) -> list[CheckResult]:
    """R2's monotonicity and range statements on random parameters (eta, c1, c2 > 0)."""
    s_grid = np.linspace(0.05, 5.0, 200)[None]
    eta = rng.uniform(0.05, 2.0, (draws, 1))
    c1 = rng.uniform(0.05, 1.0, (draws, 1))
    c2 = rng.uniform(0.05, 1.0, (draws, 1))
    lam1 = rng.uniform(0.01, 3.0, (draws, 1))
    lam2 = rng.uniform(0.0, 3.0, (draws, 1))
    cf = isotropic_closed_forms(s_grid, eta, c1, c2, lam1, lam2)
    fac = cf["factor"]
    cf_eta = isotropic_closed_forms(1.3, np.linspace(0.0, 3.0, 200)[None], c1, c2, lam1, lam2)
    # Factors are O(1) and each is rounded to within 2 eps, so comparisons against 1 and
    # differences between neighbours are exact up to 4 eps (Phi_ii <= 5: 20 eps).
    round_off = 4 * np.finfo(float).eps
    where = f"{draws} random (eta, c1, c2, lambda1, lambda2) x 200 s_i"
    return [
        verify(
            "R2",
            "factor in (0, 1]",
            "eq:phi shrink factors lie in (0, 1] (eta, c1, c2 > 0)",
            "max(factor) on grid",
            float(fac.max()),
            1.0 + round_off,
            f"{where}; min factor {fac.min():.3g} > 0",
        ),
        verify(
            "R2",
            "factor decreasing in s_i (lambda1 > 0)",
            "eq:phi shrink factors decrease with s_i for lambda1 > 0",
            "max increase between s_i",
            float(np.diff(fac, axis=1).max()),
            round_off,
            where,
        ),
        verify(
            "R2",
            "Phi_ii rises with s_i",
            "eq:singular value of Phi rises with s_i",
            "max decrease between s_i",
            float(-np.diff(cf["Phi"], axis=1).min()),
            5 * round_off,
            where,
        ),
        verify(
            "R2",
            "Phi_ii falls with eta",
            "eq:singular value of Phi falls with eta",
            "max increase between eta",
            float(np.diff(cf_eta["Phi"], axis=1).max()),
            5 * round_off,
            f"{draws} random parameter draws x 200 eta in [0, 3], s_i = 1.3",
        ),
    ]


def projection_checks(rng: np.random.Generator, n_random: int) -> list[CheckResult]:
    """How the second pass answers a first-pass error: by the scalar gamma inside the setup (any
    Theta*, Sigma_o), and by gamma P_M when the action noise lies along a subspace M."""
    worst = 0.0
    for k in range(n_random):
        d = 2 + k % 5
        base = random_problem(rng, d)
        eta = float(rng.uniform(0.1, 1.0))
        lam2 = float(rng.uniform(0.0, 1.0))
        p = replace(base, sigma_eta=eta**2 * np.eye(d), sigma_z=np.eye(d))
        gamma = base.c1**2 * eta**2 / (base.c1**2 * eta**2 + base.c2**2 + lam2)
        worst = max(
            worst, float(np.abs(second_pass_input_jacobian(p, lam2) - gamma * np.eye(d)).max())
        )
    d, k_m, eta_m, lam_m = 5, 2, 0.3, 0.1
    q, _ = np.linalg.qr(rng.standard_normal((d, d)))
    basis = q[:, :k_m]
    proj = basis @ basis.T
    p_m = replace(
        random_problem(rng, d),
        theta=basis @ rng.standard_normal((k_m, d)),
        sigma_eta=eta_m**2 * proj,
        sigma_z=np.eye(d),
    )
    jac_m = second_pass_input_jacobian(p_m, lam_m)
    gamma_m = p_m.c1**2 * eta_m**2 / (p_m.c1**2 * eta_m**2 + p_m.c2**2 + lam_m)
    off_part = float(np.abs(jac_m @ (np.eye(d) - proj)).max())
    return [
        verify(
            "R2",
            "setup: second pass answers errors by a scalar",
            "no projection-like behaviour (Sigma_eta = eta^2 I, Sigma_z = I, any Theta*, Sigma_o)",
            "max |c1 C2 - gamma I|",
            worst,
            1e-12,  # a well-conditioned 2d x 2d solve: round-off only
            f"{n_random} random Theta*, Sigma_o; gamma = c1^2 eta^2/(c1^2 eta^2 + c2^2 + lambda2)",
        ),
        verify(
            "R2",
            "beyond setup: noise along M -> c1 C2 = gamma P_M",
            "'neither returned to nor retained on any low-dim subspace' (generalised)",
            "max |c1 C2 - gamma P_M|",
            float(np.abs(jac_m - gamma_m * proj).max()),
            1e-12,  # as above
            f"d={d}, dim M={k_m}, rank-{k_m} Theta*: the off-M part of a first-pass error is "
            f"removed (|c1 C2 (I - P_M)| = {off_part:.1e}), the on-M part scaled by "
            f"{gamma_m:.3f}: projection-like, so the generalised claim does not hold",
        ),
    ]


def faithfulness_checks(rng: np.random.Generator) -> list[CheckResult]:
    """The paper's first stage versus MIP's first pass (regression of a on o alone)."""
    eta, c1, c2, lam1, lam2 = (ISO[k] for k in ("eta", "c1", "c2", "lam1", "lam2"))
    p_iso = isotropic_problem(ISO_S, eta, c1, c2)
    fac_faithful = np.diag(faithful_composed_map(p_iso, lam1, lam2)) / ISO_S
    fac_paper = np.diag(composed_map(p_iso, lam1, lam2)) / ISO_S
    p_gen = random_problem(rng, 4)
    paper0 = np.diag(composed_map(p_iso, 0.0, lam2))[0] / ISO_S[0]
    params = f"eta={eta}, c1={c1}, c2={c2}, lambda2={lam2}"
    return [
        verify(
            "R2",
            "faithful first pass: factor constant in s_i",
            "with MIP's first pass (regress a on o only) the composed factor is constant",
            "spread of factor over s_i",
            float(np.ptp(fac_faithful)),
            1e-12,
            f"faithful {fac_faithful[0]:.4f} for all s_i; "
            f"paper's {fac_paper.min():.4f}..{fac_paper.max():.4f} ({params}, lambda1={lam1})",
        ),
        verify(
            "R2",
            "faithful first pass, lambda1=0: Phi = Theta*",
            "MIP-faithful surrogate with lambda1 = 0 returns E[a|o] = Theta* o",
            "max rel err",
            _relative(faithful_composed_map(p_gen, 0.0, 0.7), p_gen.theta),
            1e-12,
            "random general d=4 instance, lambda2 = 0.7",
        ),
        info(
            "R2",
            "paper surrogate, lambda1=0: factor",
            "paper's Phi at lambda1 = 0 is not Theta* (stage 1 fitted with w, used without it)",
            "factor",
            float(paper0),
            params,
        ),
    ]


def run_checks(
    rng: np.random.Generator, cfg: RidgeConfig = RidgeConfig(), progress: bool = False
) -> tuple[list[CheckResult], dict[str, object]]:
    """Every R1/R2 check. Returns the check rows and the data behind the CSVs and figures."""
    results = symbolic_checks(progress)
    results += general_checks(rng, cfg.n_random)
    results.append(isotropic_numeric_check())
    mc_results, mc_rows = monte_carlo_checks(rng, cfg.mc_sizes, progress)
    results += mc_results
    results += r2_grid_checks(rng, cfg.grid_draws)
    results += projection_checks(rng, cfg.n_random // 4 + 1)
    results += faithfulness_checks(rng)
    eta, c1, c2, lam2 = ISO["eta"], ISO["c1"], ISO["c2"], ISO["lam2"]
    params = {"eta": eta, "c1": c1, "c2": c2, "lambda2": lam2}
    curves = shrink_factor_curves(np.linspace(0.01, 4.0, 200), eta, c1, c2, (0.0, 0.1, 1.0), lam2)
    demo = off_subspace_demo(eta, c1, c2, lam2, np.array([0.6, 0.8]))
    data = {
        "monte_carlo": mc_rows,
        "shrink_curves": curves,
        "shrink_params": params,
        "off_subspace": demo,
    }
    return results, data
