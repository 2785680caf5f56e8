"""The E2 check rows of ``python -m theory``, in the order of the paper's argument.

Paper appendix ``app:theory``: the exact rows (:func:`symbolic_checks`: a scalar Gaussian target,
the Hoelder step, the counterexamples to ``lemma:avg velocity bound``), the matrix forms of the
Gaussian field against autograd (:func:`autograd_checks`), the lemmas and the theorem on one
precomputed Gaussian grid (:func:`gaussian_grid_checks`: one function per statement, from
:mod:`~theory.lipschitz_bound.lemmas` and :mod:`~theory.lipschitz_bound.theorem`), the Hoelder
step on a dense grid, the tightness of the bounds, the mixtures and the bimodal target
(:mod:`~theory.lipschitz_bound.mixture_checks`). :func:`run_checks` runs them all.
"""

from __future__ import annotations

import numpy as np
import sympy as sp
import torch

from theory.check_table import CheckResult, refute, verify
from theory.lipschitz_bound import lemmas, theorem
from theory.lipschitz_bound.closed_forms import (
    KAP,
    symbolic_lemma_counterexamples,
    symbolic_residuals,
)
from theory.lipschitz_bound.gaussian import (
    GaussianTarget,
    gaussian_field,
    gaussian_field_torch,
    gaussian_log_density_torch,
    local_gaussian,
    make_targets,
)
from theory.lipschitz_bound.grid import DEFAULT, LipschitzConfig, gaussian_grid
from theory.lipschitz_bound.mixture_checks import bimodal_study, mixture_checks
from theory.lipschitz_bound.theorem import (
    holder_grid_check,
    scalar_tightness,
    tightness_rows,
    tightness_summary,
)


def symbolic_checks() -> list[CheckResult]:
    """The exact (sympy) rows: scalar Gaussian field, Hoelder step, the false lemma."""
    results = []
    for name, expr in symbolic_residuals().items():
        nonzero = 0.0 if sp.simplify(expr) == 0 else 1.0
        results.append(
            verify("E2", f"sympy: {name}", name, "nonzero residual", nonzero, 0.0, "exact simplify")
        )
    for name, expr in symbolic_lemma_counterexamples().items():
        positive = all(float(expr.subs(KAP, k)) > 0 for k in (1e-3, 0.1, 1, 10, 1e3))
        results.append(
            refute(
                "E2",
                f"sympy: lemma:avg velocity bound, {name}",
                "int_s^t ||d/dx b*||_op <= log sqrt((k(1-t)^2+t^2)/(k(1-s)^2+s^2))",
                "violation at kappa=1",
                float(expr.subs(KAP, 1)) if positive else 0.0,
                0.0,
                f"exact, scalar Gaussian: violation = {sp.sstr(expr)} > 0 for every kappa > 0",
            )
        )
    return results


def autograd_checks(
    targets: list[GaussianTarget], n_points: int, rng: np.random.Generator
) -> list[CheckResult]:
    """The matrix-form field and its Jacobians against torch autograd; the continuity equation."""
    worst_jac, worst_cont = 0.0, 0.0
    for target in targets:
        for _ in range(n_points):
            o = rng.standard_normal(target.d_o)
            kappa = float(np.exp(rng.uniform(np.log(0.01), np.log(100))))
            g = local_gaussian(target, o, np.array([kappa]), 1)
            scale = float(g.sigma[0, 0, 0] / target.cov(torch.as_tensor(o)).detach().numpy()[0, 0])
            t = float(rng.uniform(0.01, 0.99))
            x = rng.standard_normal(target.d_a)
            b_np, a_np, e_np = gaussian_field(g, x[None], t)
            xt, ot = torch.as_tensor(x), torch.as_tensor(o)

            def field_fn(xx, oo, target=target, scale=scale, t=t):
                return gaussian_field_torch(target, scale, xx, oo, t)

            jx, jo = torch.autograd.functional.jacobian(field_fn, (xt, ot))
            b_t = field_fn(xt, ot).numpy()
            ref = 1 + np.abs(jx.numpy()).max() + np.abs(jo.numpy()).max()
            worst_jac = max(
                worst_jac,
                np.abs(b_np[0] - b_t).max() / ref,
                np.abs(a_np[0] - jx.numpy()).max() / ref,
                np.abs(e_np[0] - jo.numpy().reshape(e_np[0].shape)).max() / ref,
            )
            # Continuity equation d/dt log p + div b + b . grad log p = 0 (for fixed o).
            xr = xt.clone().requires_grad_(True)
            tr = torch.tensor(t, dtype=torch.float64, requires_grad=True)
            logp = gaussian_log_density_torch(target, scale, xr, ot, tr)
            dlogp_dt, grad_x = torch.autograd.grad(logp, (tr, xr))
            div_b = torch.trace(jx)
            resid = float(dlogp_dt + div_b + torch.as_tensor(b_t) @ grad_x)
            worst_cont = max(
                worst_cont, abs(resid) / (1 + abs(float(dlogp_dt)) + abs(float(div_b)))
            )
    # Both sides are double-precision evaluations of the same closed form; the solves with S_t
    # (eigenvalues in [~1e-4, ~1e2]) lose at most ~6 digits, so 1e-9 relative is round-off only.
    where = f"{len(targets)} families x {n_points} random (x, t, o, kappa)"
    return [
        verify(
            "E2",
            "b*, A_t, E_t formulas vs autograd",
            "matrix form of b*_t and its Jacobians",
            "max rel err",
            worst_jac,
            1e-9,
            where,
        ),
        verify(
            "E2",
            "b* solves the continuity equation",
            "d/dt p_t + div(p_t b*) = 0",
            "max rel residual",
            worst_cont,
            1e-9,
            where,
        ),
    ]


def gaussian_grid_checks(
    targets: list[GaussianTarget], cfg: LipschitzConfig, rng: np.random.Generator, progress: bool
) -> tuple[list[CheckResult], list[dict[str, object]], dict[str, np.ndarray]]:
    """ODEs, lemmas and the theorem on every Gaussian family and kappa of the grid.

    Integrates the grid once (:func:`~theory.lipschitz_bound.grid.gaussian_grid`), then one row
    per statement (:func:`~theory.lipschitz_bound.lemmas.lemma_rows`,
    :func:`~theory.lipschitz_bound.theorem.theorem_rows`). Returns the rows, the tightness rows
    and the contractivity curves.
    """
    grid = gaussian_grid(targets, cfg, rng, progress)
    results = lemmas.lemma_rows(grid) + theorem.theorem_rows(grid)
    return results, tightness_rows(grid), lemmas.contractivity_curves(grid)


def run_checks(
    rng: np.random.Generator, cfg: LipschitzConfig = DEFAULT, progress: bool = False
) -> tuple[list[CheckResult], dict[str, object]]:
    """Every E2 check. Returns the check rows and the data behind the CSVs and figures."""
    targets = make_targets(rng, cfg.vector_dims)
    results = symbolic_checks()
    results += autograd_checks(targets, cfg.autograd_points, rng)
    grid_results, tight_rows, curves = gaussian_grid_checks(targets, cfg, rng, progress)
    results += grid_results
    results.append(holder_grid_check())
    results += tightness_summary(tight_rows, cfg.kappas)
    mix_results, mix_rows = mixture_checks(rng, cfg, progress)
    results += mix_results
    bim_results, bim_data = bimodal_study(cfg, progress)
    results += bim_results
    data = {
        "tightness": tight_rows,
        "contractivity": curves,
        "scalar_asymptotics": scalar_tightness(np.logspace(-4, 6, 41)),
        "mixture": mix_rows,
        "bimodal": bim_data,
    }
    return results, data
