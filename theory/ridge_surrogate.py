"""The linear ridge surrogate of MIP (paper appendix "Regularization does not account for manifold
adherence", label ``app:reg``), re-derived and checked. Claims R1 and R2.

Model (paper, "Setup"): ``a = Theta* o + eta``, ``w = c1 a + c2 z`` with ``o``, ``eta``, ``z``
independent, zero mean, covariances ``Sigma_o``, ``Sigma_eta``, ``Sigma_z``; predictor
``a_hat = B o + C w``.

Statements of the paper and our verdicts (each is a check in :func:`run_checks`):

* Normal equations of ``min E||Bo + Cw - a||^2 + lambda ||B||_F^2`` (sec:ridge o to a) and of the
  ridge-on-C problem (sec:ridge a to a): **correct** (derived again from the population objective
  with sympy; the paper's second-moment blocks Sigma_11 ... Sigma_a2 match the generative model).
* Ridge on B: ``B = (i)(ii)``, ``C = [Sigma_a1 - B(Sigma_11 + lambda I)] Sigma_21^{-1}``, with
  ``(i) = c2^2/c1 Sigma_z`` and the simplified ``(ii)``: **correct** (random SPD covariances,
  random invertible Theta*, d = 2..6, to round-off). Isotropic specialization
  ``B = diag(c2^2 s_i / D1_i)``, ``C = diag((1 - (1+lambda) c2^2 / D1_i)/c1)`` with
  ``D1_i = lambda c1^2 s_i^2 + (1+lambda)(c1^2 eta^2 + c2^2)``, and the shrink factor
  (eq:shrink factor) ``rho_i = c2^2 / D1_i``: **correct** (exact, sympy).
* Ridge on C: the block expressions for B and C: **correct**; the isotropic
  ``B = diag((c2^2 + lambda) s_i / D2)``, ``C = c1 eta^2 / D2 I`` with
  ``D2 = c1^2 eta^2 + c2^2 + lambda``: **correct**. The block formula simplifies, for any
  covariances, to ``C = c1 Sigma_eta (c1^2 Sigma_eta + c2^2 Sigma_z + lambda I)^{-1}`` and
  ``B = (I - c1 C) Theta*`` (derived here, checked numerically): C does not depend on Theta* or
  Sigma_o at all.
* Composition ``Phi = B2 + c1 C2 B1`` (eq:singular value of Phi) and its shrink factor
  (eq:phi shrink): **correct** (exact). Special cases -- lambda = 0: constant shrinkage;
  lambda = eta = 0: B = Theta*; c2 = 0: B = 0 (needs eta > 0 or lambda > 0, otherwise the
  minimiser is not unique); lambda1 = 0: no s_i-dependent shrinkage; eta = 0: Phi = Theta*:
  **correct** (exact).
* R2, "the factors lie in (0, 1] and decrease with s_i (for lambda1 > 0)": **correct** (exact:
  ``1 - factor`` and ``d factor / d s_i`` reduce to manifestly signed expressions; for
  eta, c1, c2 > 0 the factor is even < 1). "The quantity in eq:singular value of Phi rises with
  s_i and falls with eta": **correct** (parameter grid).
* "The map lacks any projection-like behavior: once a point is off-manifold, it is neither
  returned to nor retained on any low-dimensional subspace": **holds inside the paper's setup**
  (Sigma_eta = eta^2 I and MIP's z ~ N(0, I)), in fact for any Theta* and Sigma_o, because the
  second pass answers a perturbation of its action input by the scalar
  ``c1^2 eta^2 / (c1^2 eta^2 + c2^2 + lambda2)``. It **does not extend** beyond isotropic action
  noise: when a|o varies only along a subspace M (Sigma_eta = eta^2 P_M, the linear picture of a
  data manifold) the same formulas give ``c1 C2 = gamma P_M``, which removes the off-M part of a
  first-pass error exactly and keeps the output on the conditional support
  ``Theta* o + range(Sigma_eta)`` -- projection-like. The mechanism is the injected noise c2 z,
  not the ridge penalty (lambda2 only weakens it), so "regularization alone does not account for
  manifold adherence" survives.
* Faithfulness to MIP: MIP's first pass is trained with I_0 = 0, i.e. it regresses a on o alone;
  the paper's first stage instead fits B1 jointly with C1 on (o, w) and then drops w at
  inference. With the faithful first pass ``B1 = Theta* Sigma_o (Sigma_o + lambda1 I)^{-1}`` the
  isotropic composed factor is ``(c2^2 + lambda2 + c1^2 eta^2/(1 + lambda1)) / D2``: constant in
  s_i, and exactly 1 (Phi = Theta* = E[a|o]) at lambda1 = 0. The s_i-dependence of the paper's
  factor is a property of its first-stage choice, not of MIP. The second stage (c1 = t*,
  c2 = 1 - t*, ridge on the action input) matches MIP's second pass.
"""

from __future__ import annotations

from dataclasses import dataclass, replace
from functools import cache

import numpy as np
import sympy as sp
from tqdm.auto import tqdm

from theory.check_table import CheckResult, info, verify

# ----------------------------------------------------------------------------------------------
# Symbolic part: the isotropic specialization is scalar per direction.
# ----------------------------------------------------------------------------------------------

S, ETA, C1, C2, LAM, LAM1, LAM2 = sp.symbols("s eta c1 c2 lambda lambda1 lambda2", positive=True)


def gaussian_expectation(expr: sp.Expr, variables: tuple[sp.Symbol, ...]) -> sp.Expr:
    """E[expr] for a polynomial in independent standard normal ``variables``.

    Uses E[x^n] = (n - 1)!! for even n and 0 for odd n, monomial by monomial.
    """
    poly = sp.Poly(sp.expand(expr), *variables)
    total = sp.Integer(0)
    for powers, coeff in poly.terms():
        moment = sp.Integer(1)
        for n in powers:
            moment *= 0 if n % 2 else sp.factorial2(n - 1)
        total += coeff * moment
    return sp.simplify(total)


@cache
def derive_isotropic(penalty: str) -> dict[str, sp.Expr]:
    """Population ridge solution for one direction of the isotropic specialization.

    Direction i: ``a = s o + eta e``, ``w = c1 a + c2 z`` with o, e, z independent N(0, 1); the
    objective ``E(b o + c w - a)^2 + lambda p^2`` with ``p = b`` (``penalty="B"``) or ``p = c``
    (``penalty="C"``). Returns the objective, its half-gradients and the solution ``b``, ``c``.
    """
    if penalty not in ("B", "C"):
        raise ValueError(f"penalty must be 'B' or 'C', got {penalty!r}")
    o, e, z, b, c = sp.symbols("o e z b c", real=True)
    a = S * o + ETA * e
    w = C1 * a + C2 * z
    objective = gaussian_expectation((b * o + c * w - a) ** 2, (o, e, z))
    objective += LAM * (b**2 if penalty == "B" else c**2)
    grad_b = sp.expand(sp.diff(objective, b) / 2)
    grad_c = sp.expand(sp.diff(objective, c) / 2)
    sol = sp.solve([grad_b, grad_c], [b, c], dict=True)[0]
    return {
        "objective": objective,
        "grad_b": grad_b,
        "grad_c": grad_c,
        "b_sym": b,
        "c_sym": c,
        "B": sp.simplify(sol[b]),
        "C": sp.simplify(sol[c]),
    }


def paper_isotropic() -> dict[str, sp.Expr]:
    """The formulas as printed in the paper's isotropic specialization (one direction)."""
    d1 = LAM * C1**2 * S**2 + (1 + LAM) * (C1**2 * ETA**2 + C2**2)
    d2 = C1**2 * ETA**2 + C2**2 + LAM
    # Scalar versions of the printed second-moment blocks.
    blocks = {
        "S11": sp.Integer(1),
        "S12": C1 * S,
        "S21": C1 * S,
        "S22": C1**2 * (S**2 + ETA**2) + C2**2,
        "Sa1": S,
        "Sa2": C1 * (S**2 + ETA**2),
    }
    d1_12 = d1.subs(LAM, LAM1)
    d2_12 = d2.subs(LAM, LAM2)
    phi_line2 = (C2**2 + LAM2) * S / d2_12 + C1 * (C1 * ETA**2 / d2_12) * (C2**2 * S / d1_12)
    phi_line3 = S / d2_12 * (C2**2 + LAM2 + C1**2 * ETA**2 * C2**2 / d1_12)
    return {
        **blocks,
        "B_ridgeB": C2**2 * S / d1,
        "C_ridgeB": (1 - (1 + LAM) * C2**2 / d1) / C1,
        "i_ridgeB": C2**2 / C1,
        "ii_ridgeB": C1 * S / d1,
        "rho": C2**2 / d1,
        "B_ridgeC": (C2**2 + LAM) * S / d2,
        "C_ridgeC": C1 * ETA**2 / d2,
        "Phi_line2": phi_line2,
        "Phi_line3": phi_line3,
        "Phi_factor": phi_line3 / S,
        "D1": d1_12,
        "D2": d2_12,
    }


@cache
def symbolic_residuals() -> dict[str, sp.Expr]:
    """Each entry is (derived - printed) for one printed formula; all must simplify to 0."""
    p = paper_isotropic()
    rb = derive_isotropic("B")
    rc = derive_isotropic("C")
    b, c = rb["b_sym"], rb["c_sym"]
    res: dict[str, sp.Expr] = {}
    # Printed normal equations (ridge on B), scalar form.
    res["normal eqs (ridge on B), 1st"] = rb["grad_b"] - (
        b * (p["S11"] + LAM) + c * p["S21"] - p["Sa1"]
    )
    res["normal eqs (ridge on B), 2nd"] = rb["grad_c"] - (b * p["S12"] + c * p["S22"] - p["Sa2"])
    res["normal eqs (ridge on C), 1st"] = rc["grad_b"] - (b * p["S11"] + c * p["S21"] - p["Sa1"])
    res["normal eqs (ridge on C), 2nd"] = rc["grad_c"] - (
        b * p["S12"] + c * (p["S22"] + LAM) - p["Sa2"]
    )
    # Block factors (i), (ii) of the ridge-on-B solution evaluated from the scalar blocks.
    i_block = p["Sa1"] / p["S21"] * p["S22"] - p["Sa2"]
    ii_block = 1 / ((p["S11"] + LAM) / p["S21"] * p["S22"] - p["S12"])
    res["(i) ridge on B, isotropic"] = i_block - p["i_ridgeB"]
    res["(ii) ridge on B, isotropic"] = ii_block - p["ii_ridgeB"]
    res["B ridge on B"] = rb["B"] - p["B_ridgeB"]
    res["C ridge on B"] = rb["C"] - p["C_ridgeB"]
    res["rho_i (eq:shrink factor)"] = rb["B"] / S - p["rho"]
    res["B ridge on C"] = rc["B"] - p["B_ridgeC"]
    res["C ridge on C"] = rc["C"] - p["C_ridgeC"]
    phi = rc["B"].subs(LAM, LAM2) + C1 * rc["C"].subs(LAM, LAM2) * rb["B"].subs(LAM, LAM1)
    res["Phi (eq:singular value of Phi), line 2"] = phi - p["Phi_line2"]
    res["Phi (eq:singular value of Phi), line 3"] = phi - p["Phi_line3"]
    res["Phi shrink factor (eq:phi shrink)"] = phi / S - p["Phi_factor"]
    # Special cases.
    rho = rb["B"] / S
    res["lambda=0: shrinkage constant in s_i"] = sp.diff(rho.subs(LAM, 0), S)
    res["lambda=0: B = c2^2 s/(c1^2 eta^2 + c2^2)"] = rb["B"].subs(LAM, 0) - C2**2 * S / (
        C1**2 * ETA**2 + C2**2
    )
    res["lambda=0, eta=0: B = Theta*"] = sp.limit(rb["B"].subs(LAM, 0), ETA, 0) - S
    res["c2=0: B = 0"] = sp.limit(rb["B"], C2, 0)
    res["lambda1=0: composed factor constant in s_i"] = sp.diff((phi / S).subs(LAM1, 0), S)
    res["eta=0: Phi = Theta*"] = sp.limit(phi, ETA, 0) - S
    return res


@cache
def symbolic_r2_forms() -> dict[str, sp.Expr]:
    """R2 in exact form: residuals that must simplify to 0 against manifestly signed expressions.

    ``1 - factor = c1^2 eta^2 (D1 - c2^2) / (D1 D2)`` with
    ``D1 - c2^2 = lambda1 c1^2 s^2 + lambda1 (c1^2 eta^2 + c2^2) + c1^2 eta^2 >= 0`` shows
    factor <= 1 (and < 1 when c1 eta > 0); the factor is a sum of non-negative terms over D2 > 0;
    ``d factor / ds = -2 lambda1 c1^4 eta^2 c2^2 s / (D2 D1^2)`` shows the decrease in s.
    """
    p = paper_isotropic()
    factor, d1, d2 = p["Phi_factor"], p["D1"], p["D2"]
    d1_minus = LAM1 * C1**2 * S**2 + LAM1 * (C1**2 * ETA**2 + C2**2) + C1**2 * ETA**2
    return {
        "D1 - c2^2 expanded": d1 - C2**2 - d1_minus,
        "1 - factor (eq:phi shrink)": (1 - factor) - C1**2 * ETA**2 * d1_minus / (d1 * d2),
        "d factor/ds (eq:phi shrink)": sp.diff(factor, S)
        + 2 * LAM1 * C1**4 * ETA**2 * C2**2 * S / (d2 * d1**2),
    }


def is_zero(expr: sp.Expr) -> bool:
    """Exact test: the expression simplifies (after cancelling) to 0."""
    return sp.simplify(sp.cancel(sp.together(expr))) == 0


# ----------------------------------------------------------------------------------------------
# Numeric part: general covariances.
# ----------------------------------------------------------------------------------------------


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
# Monte Carlo.
# ----------------------------------------------------------------------------------------------


def sample_moments(
    p: RidgeProblem, n: int, rng: np.random.Generator, chunk: int = 200_000
) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """Mean-normalised sample moments from n draws of (o, eta, z), accumulated in chunks.

    Returns ``X^T X / n`` (2d, 2d), ``A^T X / n`` (d, 2d), and the first chunk's X (m, 2d) and
    a (m, d), from which :func:`influence_sd` estimates the sampling spread.
    """
    g, h, cov = generative_maps(p)
    chol = np.linalg.cholesky(cov)
    sxx = np.zeros((2 * p.d, 2 * p.d))
    sax = np.zeros((p.d, 2 * p.d))
    first_x = first_a = None
    done = 0
    while done < n:
        m = min(chunk, n - done)
        xi = rng.standard_normal((m, 3 * p.d)) @ chol.T
        x, a = xi @ g.T, xi @ h.T
        sxx += x.T @ x
        sax += a.T @ x
        if first_x is None:
            first_x, first_a = x, a
        done += m
    return sxx / n, sax / n, first_x, first_a


def influence_sd(
    p: RidgeProblem, lam: float, penalty: str, x: np.ndarray, a: np.ndarray
) -> np.ndarray:
    """Asymptotic per-entry standard deviation of sqrt(n) (Psi_hat - Psi) (d, 2d).

    Exactly ``Psi_hat - Psi = g_bar (S_hat + lam D)^{-1}`` where ``g_bar`` is the sample mean of the
    zero-mean matrices ``(a_k - Psi X_k) X_k^T - lam Psi D``; to first order the error is the
    sample mean of ``h_k = g_k (S + lam D)^{-1}``, whose per-entry sd is estimated from the draws.
    """
    sigma_x, sigma_ax = population_moments(p)
    b, c = solve_ridge(sigma_x, sigma_ax, lam, penalty)
    psi = np.hstack([b, c])
    mask = np.zeros(2 * p.d)
    mask[: p.d] = penalty == "B"
    mask[p.d :] = penalty == "C"
    prec = np.linalg.inv(sigma_x + lam * np.diag(mask))
    resid = a - x @ psi.T  # (m, d)
    px = x @ prec  # (m, 2d), rows are (P X_k)^T since P is symmetric
    const = lam * psi * mask @ prec  # (d, 2d)
    h = resid[:, :, None] * px[:, None, :] - const[None]
    return h.std(axis=0)


@dataclass(frozen=True)
class MonteCarloRow:
    """One sample size of the Monte Carlo convergence study."""

    problem: str
    penalty: str
    n: int
    max_abs_err: float
    max_z: float


def monte_carlo(
    p: RidgeProblem,
    name: str,
    lam: float,
    sizes: tuple[int, ...],
    rng: np.random.Generator,
    progress: bool = False,
) -> list[MonteCarloRow]:
    """Fit both ridge regressions on n samples (mean-normalised loss) for each n in ``sizes``.

    ``max_z`` is the largest |entry error| divided by its predicted sd/sqrt(n)
    (:func:`influence_sd`); it stays O(1) iff the fit converges to the population closed form at
    the n^-1/2 rate.
    """
    rows = []
    for n in tqdm(sizes, desc=f"ridge Monte Carlo ({name})", disable=not progress, leave=False):
        sxx, sax, x0, a0 = sample_moments(p, n, rng)
        for penalty in ("B", "C"):
            b_hat, c_hat = solve_ridge(sxx, sax, lam, penalty)
            if penalty == "B":
                b_pop, c_pop = paper_ridge_b(p, lam, simplified=True)
            else:
                b_pop, c_pop = paper_ridge_c(p, lam)
            err = np.hstack([b_hat - b_pop, c_hat - c_pop])
            sd = influence_sd(p, lam, penalty, x0, a0)
            rows.append(
                MonteCarloRow(
                    name,
                    penalty,
                    n,
                    float(np.abs(err).max()),
                    float((np.abs(err) / (sd / np.sqrt(n))).max()),
                )
            )
    return rows


def convergence_slope(rows: list[MonteCarloRow]) -> float:
    """Least-squares slope of log(max |error|) against log(n)."""
    n = np.log([r.n for r in rows])
    e = np.log([r.max_abs_err for r in rows])
    return float(np.polyfit(n, e, 1)[0])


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


# ----------------------------------------------------------------------------------------------
# The checks.
# ----------------------------------------------------------------------------------------------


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
    """Sample fits of both ridge regressions converge to the closed forms at the n^-1/2 rate."""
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
    """Does the second pass act like a projection on first-pass errors? Inside the setup, no;
    with action noise along a subspace M, yes."""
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
