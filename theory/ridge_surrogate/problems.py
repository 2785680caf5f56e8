"""The ridge problems of the surrogate for general covariances, solved numerically (claims R1, R2).

Paper appendix ``app:reg``: ``a = Theta* o + eta``, ``w = c1 a + c2 z`` with ``o``, ``eta``, ``z``
independent, zero mean, covariances ``Sigma_o``, ``Sigma_eta``, ``Sigma_z``; predictor
``a_hat = B o + C w``. Here: the population second moments from the generative model
(:func:`population_moments`) against the printed blocks (:func:`paper_blocks`); a direct solve of
the normal equations (:func:`solve_ridge`) against the printed block solutions of
``sec:ridge o to a`` (:func:`paper_ridge_b`) and ``sec:ridge a to a`` (:func:`paper_ridge_c`);
the ridge-on-C solution simplified for any covariances (:func:`ridge_c_closed_form`, derived here,
not printed); the isotropic closed forms as arrays; the composed two-pass map
(``eq:singular value of Phi``); MIP's own first pass, a regression of a on o alone
(:func:`faithful_first_pass`), in place of the paper's first stage; how the second pass answers a
first-pass error (:func:`second_pass_input_jacobian`); and the data of the figures.
"""

from __future__ import annotations

from dataclasses import dataclass, replace

import numpy as np


@dataclass(frozen=True)
class RidgeProblem:
    """Linear model ``a = theta @ o + eta``, ``w = c1 a + c2 z`` (all arrays (d, d))."""

    theta: np.ndarray
    sigma_o: np.ndarray
    sigma_eta: np.ndarray
    sigma_z: np.ndarray
    c1: float
    c2: float

    @property
    def d(self) -> int:
        return self.theta.shape[0]


def random_spd(rng: np.random.Generator, d: int, low: float = 0.3, high: float = 2.0) -> np.ndarray:
    """Random SPD (d, d) matrix with eigenvalues uniform in [low, high]."""
    q, _ = np.linalg.qr(rng.standard_normal((d, d)))
    return (q * rng.uniform(low, high, d)) @ q.T


def random_problem(rng: np.random.Generator, d: int) -> RidgeProblem:
    """Random SPD covariances and a random invertible Theta* (singular values in [0.5, 2])."""
    q1, _ = np.linalg.qr(rng.standard_normal((d, d)))
    q2, _ = np.linalg.qr(rng.standard_normal((d, d)))
    theta = (q1 * rng.uniform(0.5, 2.0, d)) @ q2.T
    return RidgeProblem(
        theta=theta,
        sigma_o=random_spd(rng, d),
        sigma_eta=random_spd(rng, d, 0.1, 1.0),
        sigma_z=random_spd(rng, d),
        c1=float(rng.uniform(0.3, 1.0)),
        c2=float(rng.uniform(0.1, 1.0)),
    )


def isotropic_problem(s: np.ndarray, eta: float, c1: float, c2: float) -> RidgeProblem:
    """The paper's isotropic specialization: Theta* = diag(s), Sigma_o = Sigma_z = I."""
    d = len(s)
    eye = np.eye(d)
    return RidgeProblem(np.diag(np.asarray(s, float)), eye, eta**2 * eye, eye, c1, c2)


def generative_maps(p: RidgeProblem) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """``X = G xi`` and ``a = H xi`` for ``xi = (o, eta, z)``.

    Returns G (2d, 3d), H (d, 3d) and Cov(xi) (3d, 3d).
    """
    d = p.d
    eye, zero = np.eye(d), np.zeros((d, d))
    g = np.block([[eye, zero, zero], [p.c1 * p.theta, p.c1 * eye, p.c2 * eye]])
    h = np.block([p.theta, eye, zero])
    cov = np.block(
        [
            [p.sigma_o, zero, zero],
            [zero, p.sigma_eta, zero],
            [zero, zero, p.sigma_z],
        ]
    )
    return g, h, cov


def population_moments(p: RidgeProblem) -> tuple[np.ndarray, np.ndarray]:
    """Sigma_X = E[X X^T] (2d, 2d) and Sigma_aX = E[a X^T] (d, 2d) from the generative model."""
    g, h, cov = generative_maps(p)
    return g @ cov @ g.T, h @ cov @ g.T


def paper_blocks(p: RidgeProblem) -> dict[str, np.ndarray]:
    """The second-moment blocks as printed in the paper."""
    tst = p.theta @ p.sigma_o @ p.theta.T
    return {
        "S11": p.sigma_o,
        "S12": p.c1 * p.sigma_o @ p.theta.T,
        "S21": p.c1 * p.theta @ p.sigma_o,
        "S22": p.c1**2 * (tst + p.sigma_eta) + p.c2**2 * p.sigma_z,
        "Sa1": p.theta @ p.sigma_o,
        "Sa2": p.c1 * (tst + p.sigma_eta),
    }


def solve_ridge(
    sigma_x: np.ndarray, sigma_ax: np.ndarray, lam: float, penalty: str
) -> tuple[np.ndarray, np.ndarray]:
    """Solve the normal equations ``Psi (Sigma_X + lam D) = Sigma_aX`` for Psi = [B C].

    ``D = diag(I, 0)`` for ``penalty="B"`` and ``diag(0, I)`` for ``"C"``. Works for population
    moments and for the mean-normalised sample moments alike. Returns B, C (each (d, d)).
    """
    d = sigma_ax.shape[0]
    mask = np.zeros(2 * d)
    if penalty == "B":
        mask[:d] = 1.0
    elif penalty == "C":
        mask[d:] = 1.0
    else:
        raise ValueError(f"penalty must be 'B' or 'C', got {penalty!r}")
    psi = np.linalg.solve(sigma_x + lam * np.diag(mask), sigma_ax.T).T
    return psi[:, :d], psi[:, d:]


def ridge_population(p: RidgeProblem, lam: float, penalty: str) -> tuple[np.ndarray, np.ndarray]:
    """Population ridge solution (B, C) of the model ``p``."""
    return solve_ridge(*population_moments(p), lam, penalty)


def paper_ridge_b(p: RidgeProblem, lam: float, simplified: bool) -> tuple[np.ndarray, np.ndarray]:
    """The paper's ridge-on-B solution ``B = (i)(ii)``, ``C = [S_a1 - B(S_11 + lam)] S_21^-1``.

    ``simplified=False`` evaluates (i), (ii) from the block definitions, ``True`` uses the paper's
    simplified (i) = c2^2/c1 Sigma_z and simplified (ii).
    """
    bl = paper_blocks(p)
    eye = np.eye(p.d)
    s21_inv = np.linalg.inv(bl["S21"])
    if simplified:
        i_term = p.c2**2 / p.c1 * p.sigma_z
        ts_inv = np.linalg.inv(p.theta @ p.sigma_o)
        inner = p.c1 * ts_inv @ p.sigma_eta + p.c2**2 / p.c1 * ts_inv @ p.sigma_z
        ii_term = np.linalg.inv(lam * p.c1 * p.theta.T + (p.sigma_o + lam * eye) @ inner)
    else:
        i_term = bl["Sa1"] @ s21_inv @ bl["S22"] - bl["Sa2"]
        ii_term = np.linalg.inv((bl["S11"] + lam * eye) @ s21_inv @ bl["S22"] - bl["S12"])
    b = i_term @ ii_term
    c = (bl["Sa1"] - b @ (bl["S11"] + lam * eye)) @ s21_inv
    return b, c


def paper_ridge_c(p: RidgeProblem, lam: float) -> tuple[np.ndarray, np.ndarray]:
    """The paper's ridge-on-C block solution ``C = (i)(ii)``, ``B = (Sigma_a1 - C S21) S11^-1``."""
    bl = paper_blocks(p)
    s11_inv = np.linalg.inv(bl["S11"])
    i_term = bl["Sa2"] - bl["Sa1"] @ s11_inv @ bl["S12"]
    ii_term = np.linalg.inv(bl["S22"] + lam * np.eye(p.d) - bl["S21"] @ s11_inv @ bl["S12"])
    c = i_term @ ii_term
    b = (bl["Sa1"] - c @ bl["S21"]) @ s11_inv
    return b, c


def ridge_c_closed_form(p: RidgeProblem, lam: float) -> tuple[np.ndarray, np.ndarray]:
    """Ridge-on-C solution simplified for any covariances (derived here, not printed).

    ``C = c1 Sigma_eta (c1^2 Sigma_eta + c2^2 Sigma_z + lam I)^{-1}``, ``B = (I - c1 C) Theta*``.
    """
    m = p.c1**2 * p.sigma_eta + p.c2**2 * p.sigma_z + lam * np.eye(p.d)
    c = p.c1 * p.sigma_eta @ np.linalg.inv(m)
    return (np.eye(p.d) - p.c1 * c) @ p.theta, c


def isotropic_closed_forms(
    s: np.ndarray, eta: float, c1: float, c2: float, lam1: float, lam2: float
) -> dict[str, np.ndarray]:
    """The paper's isotropic closed forms as diagonals (numpy): B1, C1, B2, C2, Phi, factor."""
    s = np.asarray(s, float)
    d1 = lam1 * c1**2 * s**2 + (1 + lam1) * (c1**2 * eta**2 + c2**2)
    d2 = c1**2 * eta**2 + c2**2 + lam2
    b1 = c2**2 * s / d1
    c1_diag = (1 - (1 + lam1) * c2**2 / d1) / c1
    b2 = (c2**2 + lam2) * s / d2
    c2_diag = c1 * eta**2 / d2 * np.ones_like(s)
    factor = (c2**2 + lam2 + c1**2 * eta**2 * c2**2 / d1) / d2
    return {"B1": b1, "C1": c1_diag, "B2": b2, "C2": c2_diag, "Phi": s * factor, "factor": factor}


def composed_map(p: RidgeProblem, lam1: float, lam2: float) -> np.ndarray:
    """The paper's two-pass surrogate ``Phi = B2 + c1 C2 B1`` (d, d), from population solves."""
    b1, _ = ridge_population(p, lam1, "B")
    b2, c2 = ridge_population(p, lam2, "C")
    return b2 + p.c1 * c2 @ b1


def faithful_first_pass(p: RidgeProblem, lam1: float) -> np.ndarray:
    """MIP's first pass in the linear world: ridge of a on o alone (I_0 = 0 in training).

    ``B1 = Theta* Sigma_o (Sigma_o + lam1 I)^{-1}`` (d, d).
    """
    return p.theta @ p.sigma_o @ np.linalg.inv(p.sigma_o + lam1 * np.eye(p.d))


def faithful_composed_map(p: RidgeProblem, lam1: float, lam2: float) -> np.ndarray:
    """``B2 + c1 C2 B1`` with MIP's first pass (regression on o alone) instead of the paper's."""
    b2, c2 = ridge_population(p, lam2, "C")
    return b2 + p.c1 * c2 @ faithful_first_pass(p, lam1)


def second_pass_input_jacobian(p: RidgeProblem, lam2: float) -> np.ndarray:
    """How the second pass answers a perturbation of the first-pass action: ``c1 C2`` (d, d).

    With ``a_hat = B2 o + C2 (c1 a_hat_0)``, an error ``delta`` in ``a_hat_0`` moves the output by
    ``c1 C2 delta``.
    """
    _, c2 = ridge_population(p, lam2, "C")
    return p.c1 * c2


# ----------------------------------------------------------------------------------------------
# Figures' data.
# ----------------------------------------------------------------------------------------------


def shrink_factor_curves(
    s: np.ndarray, eta: float, c1: float, c2: float, lam1_values: tuple[float, ...], lam2: float
) -> dict[str, np.ndarray]:
    """Composed shrink factor against s_i: the paper's surrogate and the MIP-faithful one."""
    out: dict[str, np.ndarray] = {"s": s}
    d2 = c1**2 * eta**2 + c2**2 + lam2
    for lam1 in lam1_values:
        out[f"paper lambda1={lam1:g}"] = isotropic_closed_forms(s, eta, c1, c2, lam1, lam2)[
            "factor"
        ]
        out[f"faithful lambda1={lam1:g}"] = np.full_like(
            s, (c2**2 + lam2 + c1**2 * eta**2 / (1 + lam1)) / d2
        )
    return out


def off_subspace_demo(
    eta: float, c1: float, c2: float, lam2: float, delta: np.ndarray
) -> dict[str, np.ndarray]:
    """Where a first-pass error ``delta`` (2,) ends up after the second pass, in R^2.

    The manifold is M = span(e1) (Theta* = diag(1, 0)). Returned: the output deviation under the
    paper's isotropic noise, under noise along M only (Sigma_eta = eta^2 e1 e1^T), and under the
    orthogonal projection onto M.
    """
    theta = np.diag([1.0, 0.0])
    eye = np.eye(2)
    iso = RidgeProblem(theta, eye, eta**2 * eye, eye, c1, c2)
    along = replace(iso, sigma_eta=eta**2 * np.diag([1.0, 0.0]))
    proj = np.diag([1.0, 0.0])
    return {
        "delta": delta,
        "isotropic noise": second_pass_input_jacobian(iso, lam2) @ delta,
        "noise along M": second_pass_input_jacobian(along, lam2) @ delta,
        "projection onto M": proj @ delta,
    }
