"""Gaussian targets a|o ~ N(mu(o), Sigma(o)) and their exact flow quantities (claim E2).

Paper appendix ``app:theory``. For a Gaussian target every quantity of the argument has a closed
form, with S_t = (1 - t)^2 I + t^2 Sigma:

    b*_t(x|o) = mu + (t Sigma - (1 - t) I) S_t^{-1} (x - t mu),
    Phi_{0,t}(z, o) = t mu + S_t^{1/2} z,
    E_t = (1 - t) S_t^{-1} [dmu + t dSigma S_t^{-1} (x - t mu)]   (one column per o-coordinate),
    Lambda_{s,t} = S_t^{1/2} S_s^{-1/2},

and kappa = 1/lambda_max(Sigma). :func:`make_targets` draws the families of the grid (scalar and
vector actions, linear and sin means, isotropic, anisotropic and o-dependent covariances);
:func:`local_gaussian` freezes one at an observation, one covariance scale per kappa; the
``gaussian_*`` functions give the field, its Jacobians A_t and E_t, the exact flow map and its
o-derivative M_t, and Lambda_{s,t}; the torch forms serve the autograd and continuity checks.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
import torch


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
