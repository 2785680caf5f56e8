"""The precomputed grids that every numeric E2 check reads (claim E2).

Paper appendix ``app:theory``. :func:`gaussian_grid` integrates each Gaussian target family over
the kappa grid, with N and N/2 RK4 steps (the pair gives every Richardson tolerance), and keeps
what the checks of the lemmas and the theorem compare: the two solutions with their bound terms,
the norms of A_t along the trajectory, f(kappa, t), and per recorded time t the matrices
Lambda_{s,t} with the integrals of ||A||_op and mu_2(A) over [s, t] (:class:`LambdaRecord`).
:func:`mixture_grid` does the same for the kappa-log-concave mixtures. Computing a grid once and
checking each statement on it keeps one function per statement of the paper and one integration.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Generic, TypeVar

import numpy as np
import torch
from tqdm.auto import tqdm

from theory.lipschitz_bound.closed_forms import contraction_rate, time_weight
from theory.lipschitz_bound.gaussian import (
    GaussianTarget,
    LocalGaussian,
    gaussian_field,
    gaussian_flow_exact,
    gaussian_lambda_exact,
    local_gaussian,
)
from theory.lipschitz_bound.mixture import MixtureTarget
from theory.lipschitz_bound.numerics import (
    BoundTerms,
    bound_terms,
    cumulative,
    integrate_flow,
    log_norm,
    op_norm,
)


@dataclass(frozen=True)
class LipschitzConfig:
    """Sizes of the E2 checks (the CLI default; tests pass smaller ones).

    n_steps must be a multiple of record_every, and record_every of 4 * lambda_every, so that
    the recorded times and the Lambda start nodes exist on the half-resolution grid used for the
    Richardson error estimates and Simpson's rule sees an even number of intervals on both.
    """

    kappas: tuple[float, ...] = (0.01, 0.03, 0.1, 0.3, 1.0, 3.0, 10.0, 30.0, 100.0)
    n_z: int = 3
    n_steps: int = 1000
    lambda_every: int = 5
    record_every: int = 100
    vector_dims: tuple[int, int] = (3, 2)
    mixture_scales: tuple[float, ...] = (0.1, 0.3, 1.0, 3.0, 10.0)
    bimodal_n_z: int = 201
    autograd_points: int = 20

    def __post_init__(self) -> None:
        if self.n_steps % self.record_every or self.record_every % (4 * self.lambda_every):
            raise ValueError(
                "need n_steps % record_every == 0 and record_every % (4 lambda_every) == 0"
            )


# The sizes of `python -m theory`.
DEFAULT = LipschitzConfig()

# The sizes of tests/test_theory.py and `python -m theory --quick`.
QUICK = LipschitzConfig(
    kappas=(0.01, 1.0, 100.0),
    n_z=2,
    n_steps=400,
    lambda_every=2,
    record_every=40,
    mixture_scales=(0.3, 3.0),
    bimodal_n_z=41,
    autograd_points=5,
)


@dataclass
class Worst:
    """Running maximum of one check's figure over target families, with where it occurred."""

    value: float = -np.inf
    where: str = ""

    def add(self, v: float, where: str) -> None:
        if v > self.value:
            self.value, self.where = float(v), where


RunT = TypeVar("RunT")


@dataclass(frozen=True)
class Grid(Generic[RunT]):
    """Target runs integrated once for all the checks, and the grid's one-line description."""

    cfg: LipschitzConfig
    runs: list[RunT]
    description: str


# ----------------------------------------------------------------------------------------------
# Gaussian targets.
# ----------------------------------------------------------------------------------------------


@dataclass(frozen=True)
class LambdaRecord:
    """Lambda_{s,t} at one recorded time t, for the start nodes s <= t present on both grids.

    ``s_nodes`` (J,) are fine-grid node indices of s. ``lam``, ``lam_c`` (J, B, d, d): RK4 Lambda
    with N and N/2 steps, ``exact`` (J, B, d, d) the closed form; ``lam_op``, ``lam_op_c`` (J, B)
    their operator norms. ``int_op``, ``int_op_c``, ``int_mu``, ``int_mu_c`` (J, B):
    int_s^t ||A||_op and int_s^t mu_2(A) by Simpson on both grids. ``log_w`` (J, B): log of the
    theorem's weight, the right-hand side of ``lemma:avg velocity bound``.
    """

    t_node: int
    t: float
    s_nodes: np.ndarray
    lam: np.ndarray
    lam_c: np.ndarray
    exact: np.ndarray
    lam_op: np.ndarray
    lam_op_c: np.ndarray
    int_op: np.ndarray
    int_op_c: np.ndarray
    int_mu: np.ndarray
    int_mu_c: np.ndarray
    log_w: np.ndarray


@dataclass(frozen=True)
class GaussianRun:
    """One target family on the kappa grid: both solutions and what the checks compare.

    ``a_op``, ``a_mu``, ``f`` (N+1, B): ||A_t||_op, mu_2(A_t) and f(kappa, t) at the fine nodes.
    """

    target: GaussianTarget
    g: LocalGaussian
    fine: BoundTerms
    coarse: BoundTerms
    a_op: np.ndarray
    a_mu: np.ndarray
    f: np.ndarray
    records: list[LambdaRecord]

    @property
    def name(self) -> str:
        return self.target.name

    @property
    def kappa(self) -> np.ndarray:
        return self.g.kappa


GaussianGrid = Grid[GaussianRun]


def _gaussian_runs(
    target: GaussianTarget, cfg: LipschitzConfig, rng: np.random.Generator
) -> tuple[BoundTerms, BoundTerms, LocalGaussian]:
    """Integrate one target family over the kappa grid with N and N/2 steps."""
    o_star = np.linspace(0.3, -0.2, target.d_o)
    g = local_gaussian(target, o_star, np.asarray(cfg.kappas), cfg.n_z)
    z = rng.standard_normal((len(g.kappa), target.d_a))
    out = []
    for n, rec_every in (
        (cfg.n_steps, cfg.record_every),
        (cfg.n_steps // 2, cfg.record_every // 2),
    ):
        sol = integrate_flow(
            lambda x, t: gaussian_field(g, x, t), z, target.d_o, n, cfg.lambda_every, rec_every
        )
        ex = [gaussian_flow_exact(g, z, t) for t in sol.t]
        out.append(
            bound_terms(sol, g.kappa, np.stack([e[0] for e in ex]), np.stack([e[1] for e in ex]))
        )
    return out[0], out[1], g


def _lambda_records(
    fine: BoundTerms,
    coarse: BoundTerms,
    g: LocalGaussian,
    a_op: np.ndarray,
    a_mu: np.ndarray,
    lambda_every: int,
) -> list[LambdaRecord]:
    """Lambda_{s,t} and the integrals of the lemmas at every recorded t of the fine solution."""
    sol, csol = fine.sol, coarse.sol
    step = int(np.lcm(2 * lambda_every, 4))  # start nodes present on both grids, even on both
    # Integrals of ||A||_op and mu_2(A) from 0 at even nodes (fine) / every 4th (coarse).
    c_op, c_mu = cumulative(a_op, sol.t[1]), cumulative(a_mu, sol.t[1])
    cc_op = cumulative(op_norm(csol.a), csol.t[1])
    cc_mu = cumulative(log_norm(csol.a), csol.t[1])
    j_f = np.flatnonzero(sol.starts % step == 0)
    j_c = np.searchsorted(csol.starts, sol.starts[j_f] // 2)
    s_nodes = sol.starts[j_f]
    records = []
    for r, t_node in enumerate(sol.records):
        ok = s_nodes <= t_node
        t = sol.t[t_node]
        jf, jc, sn = j_f[ok], j_c[ok], s_nodes[ok]
        lam, lam_c = sol.lam[jf, r], csol.lam[jc, r]
        records.append(
            LambdaRecord(
                t_node=int(t_node),
                t=float(t),
                s_nodes=sn,
                lam=lam,
                lam_c=lam_c,
                exact=np.stack([gaussian_lambda_exact(g, sol.t[n], t) for n in sn]),
                lam_op=op_norm(lam),
                lam_op_c=op_norm(lam_c),
                int_op=c_op[t_node // 2] - c_op[sn // 2],
                int_op_c=cc_op[t_node // 4] - cc_op[sn // 4],
                int_mu=c_mu[t_node // 2] - c_mu[sn // 2],
                int_mu_c=cc_mu[t_node // 4] - cc_mu[sn // 4],
                log_w=np.log(time_weight(g.kappa[None], sol.t[sn][:, None], t)),
            )
        )
    return records


def gaussian_grid(
    targets: list[GaussianTarget], cfg: LipschitzConfig, rng: np.random.Generator, progress: bool
) -> GaussianGrid:
    """Integrate every target family (draws its z from ``rng``, family by family)."""
    runs = []
    for target in tqdm(targets, desc="E2 Gaussian grid", disable=not progress, leave=False):
        fine, coarse, g = _gaussian_runs(target, cfg, rng)
        a_op, a_mu = op_norm(fine.sol.a), log_norm(fine.sol.a)
        records = _lambda_records(fine, coarse, g, a_op, a_mu, cfg.lambda_every)
        f = contraction_rate(g.kappa[None], fine.sol.t[:, None])
        runs.append(GaussianRun(target, g, fine, coarse, a_op, a_mu, f, records))
    kappas = f"{len(cfg.kappas)} kappa in [{min(cfg.kappas)}, {max(cfg.kappas)}]"
    return Grid(cfg, runs, f"{len(runs)} families x {kappas} x {cfg.n_z} z")


# ----------------------------------------------------------------------------------------------
# Kappa-log-concave mixtures.
# ----------------------------------------------------------------------------------------------


def _mixture_run(
    mix: MixtureTarget, o: float, z: np.ndarray, n_steps: int, record_every: int, lambda_every: int
) -> BoundTerms:
    """Integrate a mixture target from the points z (B,); exact x_t and M_t at every node."""
    o_b = np.full(len(z), o)
    sol = integrate_flow(mix.jacobian(o_b), z[:, None], 1, n_steps, lambda_every, record_every)
    x_exact, m_exact = mix.flow_exact(z[None], o_b[None], sol.t[:, None])
    return bound_terms(
        sol, np.full(len(z), mix.kappa), x_exact[:, :, None], m_exact[:, :, None, None]
    )


def mixture_pair(
    mix: MixtureTarget, o: float, z: np.ndarray, cfg: LipschitzConfig
) -> tuple[BoundTerms, BoundTerms]:
    """A mixture target integrated from z (B,) with N and N/2 steps."""
    fine = _mixture_run(mix, o, z, cfg.n_steps, cfg.record_every, cfg.lambda_every)
    coarse = _mixture_run(mix, o, z, cfg.n_steps // 2, cfg.record_every // 2, cfg.lambda_every)
    return fine, coarse


@dataclass(frozen=True)
class MixtureRun:
    """One kappa-log-concave mixture: both solutions, and max_(t, x) (d/dx b*_t - f(kappa, t))."""

    mix: MixtureTarget
    fine: BoundTerms
    coarse: BoundTerms
    contraction_excess: float

    @property
    def name(self) -> str:
        return f"mixture s={self.mix.sigma:g}"


MixtureGrid = Grid[MixtureRun]


MIXTURE_O = 0.4  # the observation at which the mixtures are integrated


def mixture_grid(rng: np.random.Generator, cfg: LipschitzConfig, progress: bool) -> MixtureGrid:
    """One mixture per scale s (m = 0.6 s): d/dx b* on a (t, x) grid covering the mass of every
    p_t, and the flow from cfg.n_z + 2 standard normal points drawn from ``rng``."""
    runs = []
    o = MIXTURE_O
    for scale in tqdm(
        cfg.mixture_scales, desc="E2 log-concave mixtures", disable=not progress, leave=False
    ):
        mix = MixtureTarget(m=0.6 * scale, sigma=scale, beta=1.5, gamma=0.8 * scale)
        kap = mix.kappa
        excess = -np.inf
        x_grid = torch.linspace(-6 * scale - 3, 6 * scale + 3, 801, dtype=torch.float64)
        for t in np.linspace(0.0, 1.0, 101):
            xr = x_grid.clone().requires_grad_(True)
            b = mix.field_torch(xr, torch.full_like(x_grid, o), float(t))
            (ax,) = torch.autograd.grad(b.sum(), xr)
            excess = max(excess, float(ax.max()) - float(contraction_rate(kap, t)))
        z = rng.standard_normal(cfg.n_z + 2)
        fine, coarse = mixture_pair(mix, o, z, cfg)
        runs.append(MixtureRun(mix, fine, coarse, excess))
    family = "w(o)N(mu(o)+m, s^2) + (1-w(o))N(mu(o)-m, s^2), m = 0.6 s"
    return Grid(cfg, runs, f"{family}, s in {cfg.mixture_scales}")
