"""The E2 statements on non-Gaussian targets: kappa-log-concave mixtures, and a bimodal one.

Paper appendix ``app:theory``. The theorem assumes only kappa-log-concavity; on the mixtures of
:func:`~theory.lipschitz_bound.grid.mixture_grid` (kappa = (s^2 - m^2)/s^4 > 0) the statements
that do not need a closed form are checked on the precomputed grid: Theorem ``thm:Max Daniel``
(by autograd on a (t, x) grid), the sensitivity ODE against the exact one-dimensional flow map,
``thm:lipschitz``, ``eq:holder`` and ``thm:informal`` (operator norm; the figures are those of
:mod:`~theory.lipschitz_bound.theorem`). :func:`bimodal_study` leaves the hypothesis
(kappa <= 0) and compares the flow map's o-derivative with the integral and the supremum of the
field's.
"""

from __future__ import annotations

import numpy as np
import torch

from theory.check_table import CheckResult, info, verify
from theory.lipschitz_bound.grid import LipschitzConfig, MixtureGrid, mixture_grid, mixture_pair
from theory.lipschitz_bound.mixture import BIMODAL
from theory.lipschitz_bound.numerics import ERROR_OVER_TOL, sensitivity_error
from theory.lipschitz_bound.theorem import (
    holder_excess,
    informal_excess,
    t1_forms,
    theorem_excess,
)


def mixture_rows(grid: MixtureGrid) -> list[dict[str, float]]:
    """Median over z of bound / true ||d/do Phi_{0,1}|| of the three forms, one row per mixture."""
    rows = []
    for run in grid.runs:
        m1, holder, informal = t1_forms(run.fine, "op")
        rows.append(
            {
                "sigma": run.mix.sigma,
                "m": run.mix.m,
                "kappa": run.mix.kappa,
                "time_weighted_ratio": float(np.median(run.fine.bound_t["op"][-1] / m1)),
                "holder_ratio": float(np.median(holder)),
                "informal_ratio": float(np.median(informal)),
            }
        )
    return rows


def mixture_checks(
    rng: np.random.Generator, cfg: LipschitzConfig, progress: bool
) -> tuple[list[CheckResult], list[dict[str, float]]]:
    """The contractivity bound and the theorem on kappa-log-concave, non-Gaussian targets."""
    grid = mixture_grid(rng, cfg, progress)
    fam, op = grid.description, ("op",)
    contraction = max([-np.inf] + [run.contraction_excess for run in grid.runs])
    sens = max([0.0] + [sensitivity_error(run.fine, run.coarse) for run in grid.runs])
    results = [
        verify(
            "E2",
            "thm:Max Daniel on log-concave mixtures",
            "d/dx b*_t <= f(kappa, t), non-Gaussian, kappa = (s^2 - m^2)/s^4",
            "max(d/dx b* - f)",
            contraction,
            1e-10,  # autograd of a closed form: round-off only
            f"{fam}; 101 t x 801 x",
        ),
        verify(
            "E2",
            "sensitivity ODE vs exact (mixtures)",
            "dM/dt = A M + E vs the monotone map F_t^-1(Ncdf(z))",
            ERROR_OVER_TOL,
            sens,
            1.0,
            fam,
        ),
        verify(
            "E2",
            "thm:lipschitz on log-concave mixtures",
            "time-weighted bound, every t",
            "max(1 - bound/true - tol)",
            theorem_excess(grid, op).value,
            0.0,
            fam,
        ),
        verify(
            "E2",
            "eq:holder on log-concave mixtures",
            "t = 1 form",
            "max(1 - bound/true)",
            holder_excess(grid, op),
            0.0,
            fam,
        ),
        verify(
            "E2",
            "thm:informal on log-concave mixtures",
            "L sqrt(1 + 1/k) form",
            "max(1 - bound/true)",
            informal_excess(grid, op),
            0.0,
            fam,
        ),
    ]
    return results, mixture_rows(grid)


def bimodal_study(
    cfg: LipschitzConfig, progress: bool
) -> tuple[list[CheckResult], dict[str, object]]:
    """Outside the hypothesis: a bimodal a|o whose mode weights depend smoothly on o.

    a|o ~ w(o) N(+1, 0.25^2) + (1 - w(o)) N(-1, 0.25^2), w(o) = sigmoid(1.5 o), at o = 0: the
    field is smooth in o, and V'' = 1/s^2 - (m/s^2)^2 at the midpoint is negative (kappa <= 0).
    Compares |d/do Phi_{0,1}| with int |d/do b*| along each trajectory and with the field's
    supremum, for z across [-3, 3].
    """
    mix, o = BIMODAL, 0.0
    z = np.linspace(-3, 3, cfg.bimodal_n_z)
    fine, coarse = mixture_pair(mix, o, z, cfg)
    sens_err = sensitivity_error(fine, coarse)
    int_e = fine.int_e["op"]
    m1 = np.abs(fine.m_exact[-1, :, 0, 0])
    ratio = m1 / int_e
    # The field's o-Lipschitz constant over a box of (t, x), at this o.
    x_grid = torch.linspace(-3, 3, 1201, dtype=torch.float64)
    sup_field = 0.0
    for t in np.linspace(0, 1, 101):
        ot = torch.full_like(x_grid, o).requires_grad_(True)
        (go,) = torch.autograd.grad(mix.field_torch(x_grid, ot, float(t)).sum(), ot)
        sup_field = max(sup_field, float(go.abs().max()))
    o_grid = np.linspace(-2, 2, 161)
    z_show = np.array([-1.0, -0.3, 0.0, 0.3, 1.0])
    maps = mix.flow_exact(z_show[:, None], o_grid[None], 1.0)[0]
    i = int(np.argmax(ratio))
    results = [
        verify(
            "E2",
            "sensitivity ODE vs exact (bimodal)",
            "dM/dt = A M + E holds without log-concavity",
            ERROR_OVER_TOL,
            sens_err,
            1.0,
            f"{cfg.bimodal_n_z} z in [-3, 3]",
        ),
        info(
            "E2",
            "bimodal: max |dPhi/do| / int |db*/do|",
            "kappa <= 0: the flow map can be far sharper in o than its field",
            "ratio",
            float(ratio.max()),
            f"at z={z[i]:.2f}: |dPhi/do| = {m1[i]:.3g}, int |db*/do| ds = {int_e[i]:.3g}; "
            f"median over z {np.median(ratio):.3g}",
        ),
        info(
            "E2",
            "bimodal: max |dPhi/do| / sup |db*/do|",
            "against the field's o-Lipschitz constant over t in [0,1], x in [-3,3]",
            "ratio",
            float(m1.max() / sup_field),
            f"max |dPhi/do| = {m1.max():.3g}, sup |db*/do| = {sup_field:.3g}",
        ),
    ]
    return results, {
        "z": z,
        "dphi_do": m1,
        "int_e": int_e,
        "ratio": ratio,
        "sup_field": sup_field,
        "o_grid": o_grid,
        "z_show": z_show,
        "maps": maps,
    }
