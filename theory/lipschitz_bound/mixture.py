"""Two-component Gaussian mixtures in one dimension: kappa-log-concave and bimodal targets (E2).

Paper appendix ``app:theory``. The theorem is stated for any kappa-log-concave target; these
mixtures test it beyond Gaussians. a|o ~ w(o) N(mu(o) + m, sigma^2) + (1 - w(o)) N(mu(o) - m,
sigma^2) is kappa-log-concave for m < sigma and bimodal (kappa <= 0, outside the hypothesis) for
m > sigma. In one dimension the flow map is the monotone rearrangement of N(0, 1) onto p_t, so
Phi_{0,t} and d/do Phi_{0,t} are exact (:meth:`MixtureTarget.flow_exact`) and the integrated
sensitivity ODE can be compared with them.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import scipy.special
import torch

from theory.lipschitz_bound.numerics import Jacobian

ArrayOrTensor = np.ndarray | float | torch.Tensor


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

    def weight(self, o: ArrayOrTensor) -> ArrayOrTensor:
        """w(o) = sigmoid(beta o), elementwise (torch in, torch out)."""
        return (
            torch.sigmoid(self.beta * o)
            if isinstance(o, torch.Tensor)
            else scipy.special.expit(self.beta * o)
        )

    def mean(self, o: ArrayOrTensor) -> ArrayOrTensor:
        """mu(o) = gamma sin(o), elementwise (torch in, torch out)."""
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

    def cdf_parts(
        self, a: np.ndarray, o: np.ndarray, t: np.ndarray | float
    ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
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


# The bimodal target of :func:`~theory.lipschitz_bound.mixture_checks.bimodal_study`.
BIMODAL = MixtureTarget(m=1.0, sigma=0.25, beta=1.5, gamma=0.0)
