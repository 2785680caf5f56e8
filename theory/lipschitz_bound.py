"""The sqrt(1 + 1/kappa) Lipschitz bound on the flow map (paper appendix "Theoretical analysis of
GCP's expressivity", label ``app:theory``; Theorem ``thm:informal`` in the main text). Claim E2.

Notation: source a_0 ~ N(0, I), target a_1 ~ a|o, interpolant I_t = (1 - t) a_0 + t a_1
(alpha_t = 1 - t is the noise coefficient, beta_t = t), velocity b*_t(x|o) = E[a_1 - a_0 | I_t = x],
flow map Phi_{s,t}, M_t = d/do Phi_{0,t}, A_t = d/dx b*_t, E_t = d/do b*_t along the trajectory,
Lambda_{s,t} = d/dx Phi_{s,t}; kappa is the strong log-concavity constant of a|o (for a Gaussian,
1 / lambda_max(Sigma)); f(kappa, t) = (t - kappa (1 - t)) / (kappa (1 - t)^2 + t^2) is the
contraction rate of Theorem ``thm:Max Daniel`` for this interpolant.

For a|o ~ N(mu(o), Sigma(o)), with S_t = (1 - t)^2 I + t^2 Sigma:
    b*_t(x|o) = mu + (t Sigma - (1 - t) I) S_t^{-1} (x - t mu),
    Phi_{0,t}(z, o) = t mu + S_t^{1/2} z,
    E_t = (1 - t) S_t^{-1} [dmu + t dSigma S_t^{-1} (x - t mu)]   (one column per o-coordinate).

Statements of the paper and our verdicts (each is a check in :func:`run_checks`):

* Lemma (sensitivity ODE) ``dM/dt = A_t M_t + E_t, M_0 = 0``: **correct**.
* ``Lambda_{s,t} = d/dx Phi_{s,t}`` and the Lemma ``M_t = int_0^t Lambda_{s,t} E_s ds``:
  **correct**.
* eq:M_t bound ``||M_t|| <= int_0^t ||Lambda_{s,t}||_op ||E_s|| ds``: **correct**.
* Lemma ``lemma: Lambda bound`` ``||Lambda_{s,t}||_op <= exp(int_s^t ||A||_op)``: **correct** but
  loose; its own proof gives the sharper ``exp(int_s^t mu_2(A))`` with the logarithmic norm
  ``mu_2(A) = lambda_max((A + A^T)/2)``.
* Theorem ``thm:Max Daniel`` (one-sided contractivity) ``d/dx v_t <= f(kappa, t) I``: **correct**
  on every target tested (Gaussians, where it is an equality in the top eigendirection, and
  kappa-log-concave Gaussian mixtures).
* Lemma ``lemma:avg velocity bound``: its step "``d/dx b* <= f I`` hence ``||d/dx b*||_op <= f``"
  and its conclusion ``int_s^t ||d/dx b*||_op <= log sqrt((kappa(1-t)^2+t^2)/(kappa(1-s)^2+s^2))``
  are **false as printed**. A one-sided bound does not bound the operator norm: at t = 0,
  d/dx b* = -I for every target, so ||A_0||_op = 1 > f(kappa, 0) = -1. The right-hand side is
  negative whenever kappa (1-t)^2 + t^2 < kappa (1-s)^2 + s^2 (e.g. s = 0, t = kappa/(1+kappa),
  where it equals -log(1+kappa)/2), while the left-hand side is >= 0. For a scalar Gaussian at
  (s, t) = (0, 1) the left side exceeds the right by exactly log(1 + kappa), for every kappa.
  **Corrected**: ``int_s^t mu_2(d/dx b*) <= log sqrt(...)`` (an equality for Gaussians), and with
  the log-norm version of the Lambda lemma ``||Lambda_{s,t}||_op <= sqrt(...)``, which is all the
  theorem's proof needs.
* Theorem ``thm:lipschitz`` (time-weighted bound for every t) and its t = 1 form eq:holder
  ``||M_1|| <= sqrt(1 + 1/kappa) int_0^1 ||E_s|| ds``: **correct** (the conclusion survives the
  false lemma through the corrected one); the time-weighted bound is an *equality* for Gaussian
  targets with constant isotropic covariance.
* The Hoelder step ``max_s 1/sqrt(kappa(1-s)^2 + s^2) = sqrt(1 + 1/kappa)`` with the minimiser
  s = kappa/(kappa + 1): **correct for every kappa > 0** (exact, sympy; dense grid).
* Theorem ``thm:informal`` ``||d/do Phi|| <= L sqrt(1 + 1/kappa)``: **correct**, with L the
  supremum of ||d/do b*|| along the trajectory. It is vacuous when Sigma depends on o, since then
  ||d/do b*_t(x|o)|| grows linearly in x and its supremum over x is infinite. As the variance goes
  to 0 (kappa -> infinity) the factor sqrt(1 + 1/kappa) -> 1 but L itself grows like
  sqrt(kappa)/2 |dmu| while the map's derivative stays |dmu|: the field is far *less* smooth in
  o than the flow map, and the informal bound is loose by that factor.
* Beyond the hypothesis (bimodal a|o, kappa <= 0): the flow map's o-derivative can exceed
  int ||d/do b*|| by orders of magnitude (see ``bimodal_study``), so "iteration buys at most a
  constant factor" is tied to log-concavity.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, field
from functools import cache

import numpy as np
import scipy.integrate
import scipy.special
import sympy as sp
import torch
from tqdm.auto import tqdm

from theory.check_table import CheckResult, info, refute, verify

Jacobian = Callable[[np.ndarray, float], tuple[np.ndarray, np.ndarray, np.ndarray]]

# ----------------------------------------------------------------------------------------------
# The scalar functions of the theorem.
# ----------------------------------------------------------------------------------------------


def contraction_rate(kappa: np.ndarray | float, t: np.ndarray | float) -> np.ndarray:
    """f(kappa, t) = (kappa alpha alpha' + beta beta') / (kappa alpha^2 + beta^2), alpha = 1 - t."""
    return (t - kappa * (1 - t)) / (kappa * (1 - t) ** 2 + t**2)


def time_weight(
    kappa: np.ndarray | float, s: np.ndarray | float, t: np.ndarray | float
) -> np.ndarray:
    """sqrt((kappa (1 - t)^2 + t^2) / (kappa (1 - s)^2 + s^2)), the theorem's weight."""
    return np.sqrt((kappa * (1 - t) ** 2 + t**2) / (kappa * (1 - s) ** 2 + s**2))


def holder_constant(kappa: np.ndarray | float) -> np.ndarray:
    """sqrt(1 + 1/kappa)."""
    return np.sqrt(1 + 1 / np.asarray(kappa, float))


# ----------------------------------------------------------------------------------------------
# Symbolic checks (scalar Gaussian target).
# ----------------------------------------------------------------------------------------------

T, SIG, KAP, Z = sp.symbols("t sigma kappa z", positive=True)
X, MU, DMU = sp.symbols("x mu dmu", real=True)


def symbolic_gaussian_field() -> sp.Expr:
    """b*_t(x) = E[a_1 - a_0 | I_t = x] for a_1 ~ N(mu, sigma^2), derived by integration.

    Given I_t = x, a_0 = (x - t a_1)/(1 - t), and the density of a_1 given x is proportional to
    p_0((x - t a_1)/(1 - t)) p_1(a_1) = exp(-alpha a_1^2 + beta a_1 + const); the conditional
    expectation of a_1 is the ratio of two Gaussian integrals, computed by sympy.
    """
    a1 = sp.Symbol("a1", real=True)
    al, be = sp.Symbol("alpha", positive=True), sp.Symbol("beta", real=True)
    post_mean = sp.integrate(
        a1 * sp.exp(-al * a1**2 + be * a1), (a1, -sp.oo, sp.oo)
    ) / sp.integrate(sp.exp(-al * a1**2 + be * a1), (a1, -sp.oo, sp.oo))
    a0 = (X - T * a1) / (1 - T)
    exponent = sp.Poly(sp.expand(-(a0**2) / 2 - (a1 - MU) ** 2 / (2 * SIG**2)), a1)
    alpha = -exponent.coeff_monomial(a1**2)
    beta = exponent.coeff_monomial(a1)
    mean_a1 = sp.simplify(post_mean.subs({al: alpha, be: beta}))
    return sp.simplify((a1 - a0).subs(a1, mean_a1))


@cache
def symbolic_residuals() -> dict[str, sp.Expr]:
    """(derived - claimed) for each exact statement; every entry must simplify to 0."""
    s = sp.Symbol("s", positive=True)
    st = (1 - T) ** 2 + T**2 * SIG**2
    closed = MU + (T * SIG**2 - (1 - T)) / st * (X - T * MU)
    b = symbolic_gaussian_field()
    phi = T * MU + sp.sqrt(st) * Z
    f_k = (T - KAP * (1 - T)) / (KAP * (1 - T) ** 2 + T**2)
    g_k = KAP * (1 - s) ** 2 + s**2
    s_star = sp.solve(sp.diff(g_k, s), s)
    ss = (1 - s) ** 2 + s**2 * SIG**2
    e_s = (1 - s) / ss * DMU  # d/do b* along the flow for constant sigma (see module docstring)
    weight = sp.sqrt(KAP * (1 - T) ** 2 + T**2) / sp.sqrt(g_k)
    res = {
        "b* = E[a1 - a0 | I_t = x] (scalar Gaussian)": b - closed,
        "exact flow map solves dPhi/dt = b*(Phi)": sp.diff(phi, T) - closed.subs(X, phi),
        "d/do b* = (1-t) dmu / S_t (constant sigma)": sp.diff(closed, MU) * DMU
        - (1 - T) / st * DMU,
        "d/dx b* = f(1/sigma^2, t) (contractivity, equality)": sp.diff(closed, X)
        - f_k.subs(KAP, 1 / SIG**2),
        "df/dkappa = -t(1-t)/(kappa(1-t)^2+t^2)^2 <= 0": sp.diff(f_k, KAP)
        + T * (1 - T) / (KAP * (1 - T) ** 2 + T**2) ** 2,
        "d/dt log sqrt(kappa(1-t)^2+t^2) = f(kappa,t)": sp.diff(
            sp.log(KAP * (1 - T) ** 2 + T**2) / 2, T
        )
        - f_k,
        "Hoelder: argmin_s kappa(1-s)^2+s^2 = kappa/(1+kappa)": s_star[0] - KAP / (1 + KAP),
        "Hoelder: (max_s 1/sqrt(...))^2 = 1 + 1/kappa": 1 / g_k.subs(s, s_star[0]) - (1 + 1 / KAP),
        "Hoelder: second derivative 2(1+kappa) > 0": sp.diff(g_k, s, 2) - 2 * (1 + KAP),
        # Time-weighted bound, constant sigma: the integrand is sigma (1-s)/S_s^{3/2} |dmu| times
        # sqrt(S_t)/sigma ... and d/ds [s / sqrt(S_s)] = (1 - s)/S_s^{3/2}.
        "antiderivative of (1-s)/S_s^(3/2) is s/sqrt(S_s)": sp.diff(s / sp.sqrt(ss), s)
        - (1 - s) / ss ** sp.Rational(3, 2),
        "time-weighted integrand = sigma (1-s) sqrt(S_t)/S_s^(3/2) dmu (kappa=1/sigma^2)": (
            weight * e_s
        ).subs(KAP, 1 / SIG**2)
        - sp.sqrt(st) * (1 - s) / ss ** sp.Rational(3, 2) * DMU,
        "time-weighted bound = t dmu = ||M_t|| (equality)": sp.sqrt(st)
        * (s / sp.sqrt(ss)).subs(s, T)
        - T,
    }
    return res


@cache
def symbolic_lemma_counterexamples() -> dict[str, sp.Expr]:
    """Exact expressions showing Lemma ``lemma:avg velocity bound`` false (all must be > 0).

    * RHS at s = 0, t = kappa/(1+kappa) equals -log(1+kappa)/2 < 0 <= LHS: violation log(1+kappa)/2.
    * Scalar Gaussian at (s, t) = (0, 1): LHS = int_0^1 |f(kappa,t)| dt, RHS = -log(kappa)/2;
      LHS - RHS = log(1 + kappa).
    """
    t0 = KAP / (1 + KAP)
    g = sp.log(KAP * (1 - T) ** 2 + T**2) / 2  # antiderivative of f(kappa, t)
    rhs_mid = g.subs(T, t0) - g.subs(T, 0)
    lhs_01 = -(g.subs(T, t0) - g.subs(T, 0)) + (g.subs(T, 1) - g.subs(T, t0))  # f < 0 before t0
    rhs_01 = g.subs(T, 1) - g.subs(T, 0)
    return {
        "violation at (0, kappa/(1+kappa)): 0 - RHS": sp.simplify(
            sp.expand_log(-rhs_mid, force=True)
        ),
        "violation at (0, 1): LHS - RHS": sp.simplify(sp.expand_log(lhs_01 - rhs_01, force=True)),
    }


# ----------------------------------------------------------------------------------------------
# Gaussian targets.
# ----------------------------------------------------------------------------------------------


@dataclass(frozen=True)
class GaussianTarget:
    """a | o ~ N(mu(o), Sigma(o)), a in R^{d_a}, o in R^{d_o}.

    mean: ``W o`` ("linear") or ``sin(omega W o)`` ("sin"); covariance ``L(o) L(o)^T`` with
    ``L(o) = L0 + sin(v . o) L1`` (L1 = 0 unless the covariance depends on o). The scale is set
    later, per kappa (:func:`local_gaussian`).
    """

    name: str
    w: np.ndarray
    l0: np.ndarray
    l1: np.ndarray
    v: np.ndarray
    omega: float | None = None
    isotropic_constant: bool = False

    @property
    def d_a(self) -> int:
        return self.w.shape[0]

    @property
    def d_o(self) -> int:
        return self.w.shape[1]

    def mean(self, o: torch.Tensor) -> torch.Tensor:
        lin = torch.as_tensor(self.w) @ o
        return lin if self.omega is None else torch.sin(self.omega * lin)

    def cov(self, o: torch.Tensor) -> torch.Tensor:
        lo = torch.as_tensor(self.l0) + torch.sin(torch.as_tensor(self.v) @ o) * torch.as_tensor(
            self.l1
        )
        return lo @ lo.T


def make_targets(
    rng: np.random.Generator, vector_dims: tuple[int, int] = (3, 2)
) -> list[GaussianTarget]:
    """The grid of target families: scalar and vector actions, linear and sin means, isotropic,
    anisotropic and o-dependent covariances."""
    targets = []
    d_a, d_o = vector_dims
    for mean_name, omega in (("linear", None), ("sin", 3.0)):
        w1 = np.array([[1.3]])
        targets.append(
            GaussianTarget(
                f"scalar/{mean_name}/constant",
                w1,
                np.eye(1),
                np.zeros((1, 1)),
                np.ones(1),
                omega,
                True,
            )
        )
        targets.append(
            GaussianTarget(
                f"scalar/{mean_name}/o-dependent",
                w1,
                np.eye(1),
                0.5 * np.eye(1),
                np.ones(1) * 2.0,
                omega,
            )
        )
        w = rng.standard_normal((d_a, d_o))
        q, _ = np.linalg.qr(rng.standard_normal((d_a, d_a)))
        aniso = q * np.sqrt(np.linspace(1.0, 0.25, d_a))
        l1 = 0.4 * rng.standard_normal((d_a, d_a))
        v = rng.standard_normal(d_o)
        zero = np.zeros((d_a, d_a))
        targets.append(
            GaussianTarget(f"vector/{mean_name}/isotropic", w, np.eye(d_a), zero, v, omega, True)
        )
        targets.append(GaussianTarget(f"vector/{mean_name}/anisotropic", w, aniso, zero, v, omega))
        targets.append(GaussianTarget(f"vector/{mean_name}/o-dependent", w, aniso, l1, v, omega))
    return targets


@dataclass(frozen=True)
class LocalGaussian:
    """A Gaussian target at a fixed observation, batched over B (kappa, z) pairs.

    mu (B, d), dmu (B, d, k), sigma (B, d, d), dsigma (B, k, d, d), kappa (B,),
    evals (B, d) and evecs (B, d, d) of sigma.
    """

    mu: np.ndarray
    dmu: np.ndarray
    sigma: np.ndarray
    dsigma: np.ndarray
    kappa: np.ndarray
    evals: np.ndarray = field(init=False)
    evecs: np.ndarray = field(init=False)

    def __post_init__(self) -> None:
        ev, u = np.linalg.eigh(self.sigma)
        object.__setattr__(self, "evals", ev)
        object.__setattr__(self, "evecs", u)


def local_gaussian(
    target: GaussianTarget, o_star: np.ndarray, kappas: np.ndarray, n_z: int
) -> LocalGaussian:
    """Mean, covariance and their o-derivatives (autograd) at ``o_star``, one scale per kappa.

    The covariance is rescaled so that 1/lambda_max(Sigma(o_star)) = kappa; each kappa is repeated
    ``n_z`` times (batch order: kappa-major).
    """
    o = torch.as_tensor(o_star, dtype=torch.float64)
    mu = target.mean(o).detach().numpy()
    dmu = torch.autograd.functional.jacobian(target.mean, o).numpy().reshape(target.d_a, target.d_o)
    cov = target.cov(o).detach().numpy()
    dcov = torch.autograd.functional.jacobian(target.cov, o).numpy()  # (d, d, k)
    dcov = np.moveaxis(dcov.reshape(target.d_a, target.d_a, target.d_o), -1, 0)
    scale = 1.0 / (np.asarray(kappas, float) * np.linalg.eigvalsh(cov).max())
    rep = np.repeat(scale, n_z)
    b = len(rep)
    return LocalGaussian(
        mu=np.broadcast_to(mu, (b, target.d_a)).copy(),
        dmu=np.broadcast_to(dmu, (b, target.d_a, target.d_o)).copy(),
        sigma=rep[:, None, None] * cov,
        dsigma=rep[:, None, None, None] * dcov,
        kappa=np.repeat(np.asarray(kappas, float), n_z),
    )


def _spectral(g: LocalGaussian, values: np.ndarray) -> np.ndarray:
    """U diag(values) U^T for values (B, d)."""
    return np.einsum("bij,bj,bkj->bik", g.evecs, values, g.evecs)


def gaussian_field(
    g: LocalGaussian, x: np.ndarray, t: float
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """b*_t(x|o) (B, d), A_t = d/dx b* (B, d, d), E_t = d/do b* (B, d, k) for a Gaussian target."""
    s_diag = (1 - t) ** 2 + t**2 * g.evals
    a = _spectral(g, (t * g.evals - (1 - t)) / s_diag)
    s_inv = _spectral(g, 1 / s_diag)
    dev = x - t * g.mu
    b = g.mu + np.einsum("bij,bj->bi", a, dev)
    y = np.einsum("bij,bj->bi", s_inv, dev)
    inner = g.dmu + t * np.einsum("bkij,bj->bik", g.dsigma, y)
    e = (1 - t) * np.einsum("bij,bjk->bik", s_inv, inner)
    return b, a, e


def gaussian_flow_exact(g: LocalGaussian, z: np.ndarray, t: float) -> tuple[np.ndarray, np.ndarray]:
    """Phi_{0,t}(z, o) = t mu + S_t^{1/2} z (B, d) and M_t = d/do Phi_{0,t} (B, d, k).

    d/do S^{1/2} solves the Sylvester equation R X + X R = dS (R = S^{1/2}), diagonal in the
    eigenbasis of Sigma: X_ij = (U^T dS U)_ij / (sqrt(s_i) + sqrt(s_j)).
    """
    s_diag = (1 - t) ** 2 + t**2 * g.evals
    root = np.sqrt(s_diag)
    phi = t * g.mu + np.einsum("bij,bj->bi", _spectral(g, root), z)
    ds_eig = np.einsum("bji,bkjl,blm->bkim", g.evecs, t**2 * g.dsigma, g.evecs)
    dr_eig = ds_eig / (root[:, None, :, None] + root[:, None, None, :])
    dr = np.einsum("bij,bkjl,bml->bkim", g.evecs, dr_eig, g.evecs)
    m = t * g.dmu + np.einsum("bkij,bj->bik", dr, z)
    return phi, m


def gaussian_lambda_exact(g: LocalGaussian, s: float, t: float) -> np.ndarray:
    """Lambda_{s,t} = d/dx Phi_{s,t} = S_t^{1/2} S_s^{-1/2} (B, d, d)."""
    st = (1 - t) ** 2 + t**2 * g.evals
    ss = (1 - s) ** 2 + s**2 * g.evals
    return _spectral(g, np.sqrt(st / ss))


def gaussian_field_torch(
    target: GaussianTarget, scale: float, x: torch.Tensor, o: torch.Tensor, t: float
) -> torch.Tensor:
    """The matrix-form b*_t(x|o) written directly with a linear solve (for autograd checks)."""
    mu = target.mean(o)
    sigma = scale * target.cov(o)
    eye = torch.eye(target.d_a, dtype=torch.float64)
    s_t = (1 - t) ** 2 * eye + t**2 * sigma
    return mu + (t * sigma - (1 - t) * eye) @ torch.linalg.solve(s_t, x - t * mu)


def gaussian_log_density_torch(
    target: GaussianTarget, scale: float, x: torch.Tensor, o: torch.Tensor, t: torch.Tensor
) -> torch.Tensor:
    """log p_t(x|o) of I_t ~ N(t mu, S_t)."""
    mu = target.mean(o)
    eye = torch.eye(target.d_a, dtype=torch.float64)
    s_t = (1 - t) ** 2 * eye + t**2 * scale * target.cov(o)
    dist = torch.distributions.MultivariateNormal(t * mu, covariance_matrix=s_t)
    return dist.log_prob(x)


# ----------------------------------------------------------------------------------------------
# Integration: RK4 for the trajectory, the sensitivity ODE and Lambda_{s,t}.
# ----------------------------------------------------------------------------------------------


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


# ----------------------------------------------------------------------------------------------
# Kappa-log-concave and bimodal Gaussian mixtures (1-D action, 1-D observation).
# ----------------------------------------------------------------------------------------------


@dataclass(frozen=True)
class MixtureTarget:
    """a|o ~ w(o) N(mu(o) + m, sigma^2) + (1 - w(o)) N(mu(o) - m, sigma^2).

    w(o) = sigmoid(beta o), mu(o) = gamma sin(o). Log-concave iff m < sigma, with
    kappa = inf V'' = (sigma^2 - m^2)/sigma^4 for every w in (0, 1) (V'' = 1/sigma^2 -
    (m^2/sigma^4) 4 r(1 - r) with r the posterior weight, and r = 1/2 is attained).
    """

    m: float
    sigma: float
    beta: float
    gamma: float

    @property
    def kappa(self) -> float:
        return (self.sigma**2 - self.m**2) / self.sigma**4

    def weight(self, o):
        return (
            torch.sigmoid(self.beta * o)
            if isinstance(o, torch.Tensor)
            else scipy.special.expit(self.beta * o)
        )

    def mean(self, o):
        return self.gamma * (torch.sin(o) if isinstance(o, torch.Tensor) else np.sin(o))

    def field_torch(self, x: torch.Tensor, o: torch.Tensor, t: float) -> torch.Tensor:
        """b*_t(x|o) (B,) for x, o (B,): posterior-weighted Gaussian component fields."""
        s_t = (1 - t) ** 2 + t**2 * self.sigma**2
        k_t = (t * self.sigma**2 - (1 - t)) / s_t
        mu = self.mean(o)
        mean_p, mean_m = mu + self.m, mu - self.m
        # Posterior weight of the + component: sigmoid of the log-odds (log w/(1-w) = beta o).
        log_odds = self.beta * o - ((x - t * mean_p) ** 2 - (x - t * mean_m) ** 2) / (2 * s_t)
        r = torch.sigmoid(log_odds)
        b_p = mean_p + k_t * (x - t * mean_p)
        b_m = mean_m + k_t * (x - t * mean_m)
        return r * b_p + (1 - r) * b_m

    def jacobian(self, o_value: np.ndarray) -> Jacobian:
        """``jac(x, t)`` for :func:`integrate_flow`: b, A = db/dx, E = db/do by autograd."""
        o_np = np.asarray(o_value, float)

        def jac(x: np.ndarray, t: float):
            xt = torch.tensor(x[:, 0], dtype=torch.float64, requires_grad=True)
            ot = torch.tensor(o_np, dtype=torch.float64, requires_grad=True)
            b = self.field_torch(xt, ot, float(t))
            gx, go = torch.autograd.grad(b.sum(), (xt, ot))  # batch entries are independent
            return (
                b.detach().numpy()[:, None],
                gx.numpy()[:, None, None],
                go.numpy()[:, None, None],
            )

        return jac

    def cdf_parts(self, a: np.ndarray, o: np.ndarray, t: np.ndarray | float):
        """F_t(a|o), p_t(a|o) and dF_t/do of I_t's marginal (broadcast over a, o, t)."""
        s_root = np.sqrt((1 - t) ** 2 + t**2 * self.sigma**2)
        w = self.weight(o)
        dw = self.beta * w * (1 - w)
        mu = self.mean(o)
        dmu = self.gamma * np.cos(o)
        u_p = (a - t * (mu + self.m)) / s_root
        u_m = (a - t * (mu - self.m)) / s_root
        cdf_p, cdf_m = scipy.special.ndtr(u_p), scipy.special.ndtr(u_m)
        cdf = w * cdf_p + (1 - w) * cdf_m
        phi_p = np.exp(-(u_p**2) / 2) / np.sqrt(2 * np.pi)
        phi_m = np.exp(-(u_m**2) / 2) / np.sqrt(2 * np.pi)
        pdf = (w * phi_p + (1 - w) * phi_m) / s_root
        dcdf = dw * (cdf_p - cdf_m) - t * dmu * pdf
        return cdf, pdf, dcdf

    def flow_exact(
        self, z: np.ndarray, o: np.ndarray, t: np.ndarray | float
    ) -> tuple[np.ndarray, np.ndarray]:
        """Phi_{0,t}(z, o) and d/do Phi_{0,t}, exactly (broadcast over z, o, t).

        In one dimension an ODE flow is increasing in z and pushes N(0, 1) to p_t, so it is the
        monotone rearrangement F_t^{-1}(Ncdf(z)); implicit differentiation of
        F_t(Phi|o) = Ncdf(z) gives d/do Phi = -dF_t/do / p_t at Phi.
        """
        z, o, t = np.broadcast_arrays(
            np.asarray(z, float), np.asarray(o, float), np.asarray(t, float)
        )
        target = scipy.special.ndtr(z)
        span = abs(self.m) + abs(self.gamma) + 12 * max(1.0, self.sigma)
        lo, hi = np.full(z.shape, -span), np.full(z.shape, span)
        for _ in range(80):  # 2 span / 2^80 is far below the spacing of doubles
            mid = (lo + hi) / 2
            s_root = np.sqrt((1 - t) ** 2 + t**2 * self.sigma**2)
            w, mu = self.weight(o), self.mean(o)
            cdf = w * scipy.special.ndtr((mid - t * (mu + self.m)) / s_root) + (
                1 - w
            ) * scipy.special.ndtr((mid - t * (mu - self.m)) / s_root)
            below = cdf < target
            lo, hi = np.where(below, mid, lo), np.where(below, hi, mid)
        a = (lo + hi) / 2
        _, pdf, dcdf = self.cdf_parts(a, o, t)
        return a, -dcdf / pdf


# ----------------------------------------------------------------------------------------------
# The checks.
# ----------------------------------------------------------------------------------------------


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


@dataclass
class _Worst:
    """Running maximum of one check's figure over target families, with where it occurred."""

    value: float = -np.inf
    where: str = ""

    def add(self, v: float, where: str) -> None:
        if v > self.value:
            self.value, self.where = float(v), where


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
    """ODEs, lemmas and the theorem on every Gaussian family and kappa of the grid."""
    keys = ("flow", "sens", "lam", "repr", "lam_lemma", "contr", "contr_eq", "opnorm_false")
    keys += ("int_false", "int_corr", "lam_corr", "thm", "thm_eq", "holder", "informal")
    worst = {k: _Worst() for k in keys}
    n_viol, n_pairs = 0, 0
    tight_rows: list[dict[str, object]] = []
    curves: dict[str, np.ndarray] = {}
    step = int(np.lcm(2 * cfg.lambda_every, 4))  # start nodes present on both grids, even on both
    for target in tqdm(targets, desc="E2 Gaussian grid", disable=not progress, leave=False):
        fine, coarse, g = _gaussian_runs(target, cfg, rng)
        sol, csol, name, kap = fine.sol, coarse.sol, target.name, g.kappa
        worst["flow"].add(error_over_tol(sol.x[::2], csol.x, fine.x_exact[::2], 1), name)
        worst["sens"].add(error_over_tol(sol.m[::2], csol.m, fine.m_exact[::2], 2), name)
        # Integrals of ||A||_op and mu_2(A) from 0 at even nodes (fine) / every 4th (coarse).
        c_op, c_mu = cumulative(op_norm(sol.a), sol.t[1]), cumulative(log_norm(sol.a), sol.t[1])
        cc_op = cumulative(op_norm(csol.a), csol.t[1])
        cc_mu = cumulative(log_norm(csol.a), csol.t[1])
        j_f = np.flatnonzero(sol.starts % step == 0)
        j_c = np.searchsorted(csol.starts, sol.starts[j_f] // 2)
        s_nodes = sol.starts[j_f]
        for r, t_node in enumerate(sol.records):
            ok = s_nodes <= t_node
            t = sol.t[t_node]
            jf, jc, sn = j_f[ok], j_c[ok], s_nodes[ok]
            lam, lam_c = sol.lam[jf, r], csol.lam[jc, r]
            exact = np.stack([gaussian_lambda_exact(g, sol.t[n], t) for n in sn])
            worst["lam"].add(error_over_tol(lam, lam_c, exact, 2), name)
            lam_op, lam_op_c = op_norm(lam), op_norm(lam_c)
            int_op, int_op_c = (
                c_op[t_node // 2] - c_op[sn // 2],
                cc_op[t_node // 4] - cc_op[sn // 4],
            )
            int_mu, int_mu_c = (
                c_mu[t_node // 2] - c_mu[sn // 2],
                cc_mu[t_node // 4] - cc_mu[sn // 4],
            )
            log_w = np.log(time_weight(kap[None], sol.t[sn][:, None], t))
            tol_lam = richardson_tol(lam_op, lam_op_c)
            # Printed Lambda lemma (true): ||Lambda||_op <= exp(int_s^t ||A||_op).
            tol = tol_lam + np.exp(int_op) * richardson_tol(int_op, int_op_c)
            worst["lam_lemma"].add(float((lam_op - np.exp(int_op) - tol).max()), name)
            # Corrected: ||Lambda||_op <= exp(int mu_2(A)) <= weight, both equalities here.
            worst["lam_corr"].add(float((lam_op - np.exp(log_w) - tol_lam).max()), name)
            worst["int_corr"].add(
                float((int_mu - log_w - richardson_tol(int_mu, int_mu_c)).max()), name
            )
            # Printed lemma:avg velocity bound: int_s^t ||A||_op <= log(weight).
            viol = (int_op - log_w - richardson_tol(int_op, int_op_c))[sn < t_node]
            n_viol += int((viol > 0).sum())
            n_pairs += viol.size
            if viol.size:
                js, jb = np.unravel_index(np.argmax(viol), viol.shape)
                where = f"{name}, s={sol.t[sn[sn < t_node][js]]:.2f}, t={t:.2f}, kappa={kap[jb]:g}"
                worst["int_false"].add(float(viol.max()), where)
        worst["repr"].add(
            error_over_tol(
                fine.repr_int[1:], coarse.repr_int[1:], fine.m_exact[sol.records][1:], 2
            ),
            name,
        )
        # Contractivity: lambda_max(A_t) <= f(kappa, t), equality for Gaussians.
        f_t = contraction_rate(kap[None], sol.t[:, None])
        lmax = log_norm(sol.a)
        worst["contr"].add(float((lmax - f_t).max()), name)
        worst["contr_eq"].add(float(np.abs(lmax - f_t).max()), name)
        worst["opnorm_false"].add(float((op_norm(sol.a) - f_t).max()), name)
        if name == "vector/linear/anisotropic":
            curves = {
                "t": sol.t,
                "kappa": kap,
                "op_norm": op_norm(sol.a),
                "log_norm": lmax,
                "f": f_t,
            }
        # Theorem, both norms, at every common node t > 0, against the exact ||M_t||.
        for norm in NORMS:
            b_f, b_c = fine.bound_t[norm][::2][1:], coarse.bound_t[norm][1:]
            true = fine.true_t[norm][::2][1:]
            tol_rel = richardson_tol(b_f, b_c) / b_f
            ratio = b_f / true
            worst["thm"].add(float((1 - ratio - tol_rel).max()), f"{name} ({norm})")
            if target.isotropic_constant:
                worst["thm_eq"].add(float((np.abs(ratio - 1) - tol_rel).max()), f"{name} ({norm})")
            m1 = fine.true_t[norm][-1]
            holder = holder_constant(kap) * fine.int_e[norm] / m1
            informal = holder_constant(kap) * fine.sup_e[norm] / m1
            # The t=1 and informal forms are never tight (ratio >= ~1.1 on this grid), so the
            # quadrature error (< 1e-6 relative, see the theorem row) cannot flip them.
            worst["holder"].add(float((1 - holder).max()), f"{name} ({norm})")
            worst["informal"].add(float((1 - informal).max()), f"{name} ({norm})")
            for i, k in enumerate(kap):
                tight_rows.append(
                    {
                        "target": name,
                        "norm": norm,
                        "kappa": float(k),
                        "z_index": i % cfg.n_z,
                        "true": float(m1[i]),
                        "time_weighted_ratio": float(fine.bound_t[norm][-1, i] / m1[i]),
                        "holder_ratio": float(holder[i]),
                        "informal_ratio": float(informal[i]),
                    }
                )
    k_lo, k_hi = min(cfg.kappas), max(cfg.kappas)
    grid = f"{len(targets)} families x {len(cfg.kappas)} kappa in [{k_lo}, {k_hi}] x {cfg.n_z} z"
    rich = "max err / (10 x Richardson est. + 1e-10)"
    results = [
        verify(
            "E2",
            "flow map: RK4 vs exact",
            "Phi_{0,t} = t mu + S_t^{1/2} z",
            rich,
            worst["flow"].value,
            1.0,
            grid,
        ),
        verify(
            "E2",
            "Lemma (sensitivity ODE)",
            "dM/dt = A_t M_t + E_t, M_0 = 0",
            rich,
            worst["sens"].value,
            1.0,
            grid,
        ),
        verify(
            "E2",
            "Lambda_{s,t} = d/dx Phi_{s,t}",
            "dLambda/dt = A_t Lambda, Lambda_{s,s} = I gives d/dx Phi_{s,t}",
            rich,
            worst["lam"].value,
            1.0,
            "every start/record pair s <= t",
        ),
        verify(
            "E2",
            "Lemma M_t = int Lambda_{s,t} E_s ds",
            "M_t = int_0^t Lambda_{s,t} E_s ds",
            rich,
            worst["repr"].value,
            1.0,
            "recorded t > 0",
        ),
        verify(
            "E2",
            "lemma: Lambda bound (printed)",
            "||Lambda_{s,t}||_op <= exp(int_s^t ||A||_op)",
            "max(||Lambda|| - exp(int||A||) - tol)",
            worst["lam_lemma"].value,
            0.0,  # tol: Richardson estimates of the RK4 Lambda and of the Simpson integral
            "true but loose",
        ),
        verify(
            "E2",
            "thm:Max Daniel (contractivity)",
            "d/dx b*_t <= f(kappa, t) I",
            "max(lambda_max(A_t) - f)",
            worst["contr"].value,
            1e-12,  # eigenvalues of an explicit symmetric matrix: round-off only
            grid,
        ),
        verify(
            "E2",
            "contractivity is an equality (Gaussian)",
            "lambda_max(A_t) = f(kappa, t), kappa = 1/lambda_max(Sigma)",
            "max |lambda_max(A_t) - f|",
            worst["contr_eq"].value,
            1e-12,
        ),
        refute(
            "E2",
            "lemma:avg velocity bound, step ||A_t||_op <= f",
            "d/dx b* <= f I implies ||d/dx b*||_op <= f",
            "max(||A_t||_op - f)",
            worst["opnorm_false"].value,
            1e-9,
            "t = 0: A_0 = -I for every target, so ||A_0||_op = 1 > f(kappa, 0) = -1",
        ),
        refute(
            "E2",
            "lemma:avg velocity bound (printed)",
            "int_s^t ||A||_op <= log sqrt((k(1-t)^2+t^2)/(k(1-s)^2+s^2))",
            "max(violation - tol)",
            worst["int_false"].value,
            0.0,  # tol (inside the value): Richardson estimate of the Simpson integral
            f"violated at {n_viol} of {n_pairs} (s<t, kappa, z) points; "
            f"worst at {worst['int_false'].where}",
        ),
        verify(
            "E2",
            "corrected lemma (log norm)",
            "int_s^t mu_2(A) <= log sqrt((k(1-t)^2+t^2)/(k(1-s)^2+s^2))",
            "max(LHS - RHS - tol)",
            worst["int_corr"].value,
            0.0,  # tol: Richardson estimate of the Simpson integral (an equality for Gaussians)
            "equality for Gaussian targets",
        ),
        verify(
            "E2",
            "corrected Lambda bound",
            "||Lambda_{s,t}||_op <= sqrt((k(1-t)^2+t^2)/(k(1-s)^2+s^2))",
            "max(||Lambda|| - weight - tol)",
            worst["lam_corr"].value,
            0.0,  # tol: Richardson estimate of the RK4 error of Lambda (an equality here)
            "equality for Gaussian targets",
        ),
        verify(
            "E2",
            "thm:lipschitz, every t (op, fro)",
            "||M_t|| <= int_0^t weight(s,t) ||E_s|| ds",
            "max(1 - bound/true - tol)",
            worst["thm"].value,
            0.0,
            f"{grid}; tightest: {worst['thm'].where}",
        ),
        verify(
            "E2",
            "thm:lipschitz is tight (constant isotropic Sigma)",
            "||M_t|| = int_0^t weight(s,t) ||E_s|| ds",
            "max(|ratio - 1| - tol)",
            worst["thm_eq"].value,
            0.0,
            "scalar and isotropic vector Gaussians with constant covariance",
        ),
        verify(
            "E2",
            "eq:holder (t = 1 form)",
            "||M_1|| <= sqrt(1 + 1/k) int_0^1 ||E_s|| ds",
            "max(1 - bound/true)",
            worst["holder"].value,
            0.0,
        ),
        verify(
            "E2",
            "thm:informal",
            "||d/do Phi|| <= L sqrt(1 + 1/k), L = max_s ||E_s|| on the trajectory",
            "max(1 - bound/true)",
            worst["informal"].value,
            0.0,
        ),
    ]
    return results, tight_rows, curves


def holder_grid_check() -> CheckResult:
    """The Hoelder step on a dense grid of kappa (the sympy rows prove it; this one would catch a
    minimiser outside [0, 1])."""
    s_dense = np.linspace(0.0, 1.0, 200_001)
    worst = 0.0
    for k in np.logspace(-4, 4, 401):
        mx = (1 / np.sqrt(k * (1 - s_dense) ** 2 + s_dense**2)).max()
        worst = max(worst, abs(mx / holder_constant(k) - 1))
    # The grid misses the minimiser by <= 2.5e-6 and the function is quadratic there, so the
    # grid maximum is low by at most (1 + k) (2.5e-6)^2 relative: ~6e-8 at k = 1e4.
    return verify(
        "E2",
        "Hoelder step, dense kappa grid",
        "max_s 1/sqrt(k(1-s)^2+s^2) = sqrt(1+1/k) for all k > 0",
        "max rel err",
        worst,
        1e-6,
        "kappa in [1e-4, 1e4]",
    )


def scalar_tightness(kappas: np.ndarray) -> dict[str, np.ndarray]:
    """Ratios of the three bounds to |d/do Phi_{0,1}| for a scalar Gaussian with constant
    variance 1/kappa, by adaptive quadrature (any kappa).

    With |dmu| = 1: the true value is 1 and E_s = (1-s)/S_s, S_s = (1-s)^2 + s^2/kappa; the
    time-weighted bound equals 1 (sympy rows); the t = 1 form is sqrt(1+1/kappa) int_0^1 E_s ds;
    the informal form sqrt(1+1/kappa) max_s E_s.
    """
    holder, informal = [], []
    for k in kappas:
        sig2 = 1 / k

        def e(s, sig2=sig2):
            return (1 - s) / ((1 - s) ** 2 + s**2 * sig2)

        peak = 1 - np.sqrt(sig2 / (1 + sig2))  # zero of dE/ds
        integral = scipy.integrate.quad(e, 0, 1, points=[peak], limit=200, epsabs=0, epsrel=1e-12)[
            0
        ]
        holder.append(holder_constant(k) * integral)
        informal.append(holder_constant(k) * e(peak))
    return {
        "kappa": kappas,
        "time_weighted_ratio": np.ones_like(kappas),
        "holder_ratio": np.array(holder),
        "informal_ratio": np.array(informal),
    }


def tightness_summary(
    tight_rows: list[dict[str, object]], kappas: tuple[float, ...]
) -> list[CheckResult]:
    """Info rows: bound / true at the ends and middle of the kappa grid (operator norm)."""
    results = []
    rows = [r for r in tight_rows if r["norm"] == "op"]
    for label in ("scalar/linear/constant", "vector/sin/anisotropic", "vector/sin/o-dependent"):
        for k in sorted({min(kappas), 1.0, max(kappas)}):
            sel = [r for r in rows if r["target"] == label and np.isclose(r["kappa"], k)]
            if not sel:
                continue
            med = {
                key: float(np.median([r[key] for r in sel]))
                for key in ("time_weighted_ratio", "holder_ratio", "informal_ratio")
            }
            results.append(
                info(
                    "E2",
                    f"tightness {label}, kappa={k:g}",
                    "bound / true ||d/do Phi_{0,1}|| (median over z)",
                    "time-weighted ratio",
                    med["time_weighted_ratio"],
                    f"t=1 form {med['holder_ratio']:.3g}, informal {med['informal_ratio']:.3g}",
                )
            )
    sa = scalar_tightness(np.array([1e6]))
    results.append(
        info(
            "E2",
            "variance -> 0 (scalar, kappa=1e6)",
            "informal bound / true grows like sqrt(kappa)/2, the t=1 form like log sqrt(kappa)",
            "informal ratio",
            float(sa["informal_ratio"][0]),
            f"t=1 form {sa['holder_ratio'][0]:.3g}, time-weighted 1; "
            f"sqrt(kappa)/2 = {np.sqrt(1e6) / 2:.0f}",
        )
    )
    return results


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


def _mixture_pair(
    mix: MixtureTarget, o: float, z: np.ndarray, cfg: LipschitzConfig
) -> tuple[BoundTerms, BoundTerms]:
    fine = _mixture_run(mix, o, z, cfg.n_steps, cfg.record_every, cfg.lambda_every)
    coarse = _mixture_run(mix, o, z, cfg.n_steps // 2, cfg.record_every // 2, cfg.lambda_every)
    return fine, coarse


def mixture_checks(
    rng: np.random.Generator, cfg: LipschitzConfig, progress: bool
) -> tuple[list[CheckResult], list[dict[str, float]]]:
    """The contractivity bound and the theorem on kappa-log-concave, non-Gaussian targets."""
    worst = {"contr": -np.inf, "sens": 0.0, "thm": -np.inf, "holder": -np.inf, "informal": -np.inf}
    rows = []
    o = 0.4
    for scale in tqdm(
        cfg.mixture_scales, desc="E2 log-concave mixtures", disable=not progress, leave=False
    ):
        mix = MixtureTarget(m=0.6 * scale, sigma=scale, beta=1.5, gamma=0.8 * scale)
        kap = mix.kappa
        # d/dx b*_t(x) <= f(kappa, t) on an (x, t) grid covering the mass of every p_t.
        x_grid = torch.linspace(-6 * scale - 3, 6 * scale + 3, 801, dtype=torch.float64)
        for t in np.linspace(0.0, 1.0, 101):
            xr = x_grid.clone().requires_grad_(True)
            b = mix.field_torch(xr, torch.full_like(x_grid, o), float(t))
            (ax,) = torch.autograd.grad(b.sum(), xr)
            worst["contr"] = max(worst["contr"], float(ax.max()) - float(contraction_rate(kap, t)))
        z = rng.standard_normal(cfg.n_z + 2)
        fine, coarse = _mixture_pair(mix, o, z, cfg)
        worst["sens"] = max(
            worst["sens"], error_over_tol(fine.sol.m[::2], coarse.sol.m, fine.m_exact[::2], 2)
        )
        b_f, b_c = fine.bound_t["op"][::2][1:], coarse.bound_t["op"][1:]
        ratio = b_f / fine.true_t["op"][::2][1:]
        worst["thm"] = max(worst["thm"], float((1 - ratio - richardson_tol(b_f, b_c) / b_f).max()))
        m1 = fine.true_t["op"][-1]
        holder = holder_constant(kap) * fine.int_e["op"] / m1
        informal = holder_constant(kap) * fine.sup_e["op"] / m1
        worst["holder"] = max(worst["holder"], float((1 - holder).max()))
        worst["informal"] = max(worst["informal"], float((1 - informal).max()))
        rows.append(
            {
                "sigma": scale,
                "m": mix.m,
                "kappa": kap,
                "time_weighted_ratio": float(np.median(fine.bound_t["op"][-1] / m1)),
                "holder_ratio": float(np.median(holder)),
                "informal_ratio": float(np.median(informal)),
            }
        )
    fam = f"w(o)N(mu(o)+m, s^2) + (1-w(o))N(mu(o)-m, s^2), m = 0.6 s, s in {cfg.mixture_scales}"
    rich = "max err / (10 x Richardson est. + 1e-10)"
    results = [
        verify(
            "E2",
            "thm:Max Daniel on log-concave mixtures",
            "d/dx b*_t <= f(kappa, t), non-Gaussian, kappa = (s^2 - m^2)/s^4",
            "max(d/dx b* - f)",
            worst["contr"],
            1e-10,  # autograd of a closed form: round-off only
            f"{fam}; 101 t x 801 x",
        ),
        verify(
            "E2",
            "sensitivity ODE vs exact (mixtures)",
            "dM/dt = A M + E vs the monotone map F_t^-1(Ncdf(z))",
            rich,
            worst["sens"],
            1.0,
            fam,
        ),
        verify(
            "E2",
            "thm:lipschitz on log-concave mixtures",
            "time-weighted bound, every t",
            "max(1 - bound/true - tol)",
            worst["thm"],
            0.0,
            fam,
        ),
        verify(
            "E2",
            "eq:holder on log-concave mixtures",
            "t = 1 form",
            "max(1 - bound/true)",
            worst["holder"],
            0.0,
            fam,
        ),
        verify(
            "E2",
            "thm:informal on log-concave mixtures",
            "L sqrt(1 + 1/k) form",
            "max(1 - bound/true)",
            worst["informal"],
            0.0,
            fam,
        ),
    ]
    return results, rows


BIMODAL = MixtureTarget(m=1.0, sigma=0.25, beta=1.5, gamma=0.0)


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
    fine, coarse = _mixture_pair(mix, o, z, cfg)
    sens_err = error_over_tol(fine.sol.m[::2], coarse.sol.m, fine.m_exact[::2], 2)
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
            "max err / (10 x Richardson est. + 1e-10)",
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


def run_checks(
    rng: np.random.Generator, cfg: LipschitzConfig = LipschitzConfig(), progress: bool = False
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
