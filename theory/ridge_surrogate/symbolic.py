"""Closed forms of the ridge surrogate, derived again with sympy (claims R1, R2).

Paper appendix "Regularization does not account for manifold adherence" (``app:reg``), in its
isotropic specialization (Theta* = diag(s_i), Sigma_o = Sigma_z = I, Sigma_eta = eta^2 I), where
every map is diagonal and each direction i is a scalar problem. :func:`derive_isotropic` solves the
population ridge problem of one direction from its objective; :func:`paper_isotropic` holds the
formulas as printed; :func:`symbolic_residuals` pairs them (derived - printed) for

* the normal equations of ``sec:ridge o to a`` (ridge on B) and ``sec:ridge a to a`` (ridge on C),
* the factors (i), (ii) of the ridge-on-B solution, B, C and the shrink factor ``eq:shrink factor``,
* B and C of the ridge-on-C solution,
* the composition ``Phi = B2 + c1 C2 B1`` (``eq:singular value of Phi``) and its factor
  (``eq:phi shrink``),
* the special cases lambda = 0, lambda = eta = 0, c2 = 0, lambda1 = 0 and eta = 0;

and :func:`symbolic_r2_forms` reduces R2's range and monotonicity statements to expressions whose
sign is evident. A residual that simplifies to 0 is an exact proof of the printed formula.
"""

from __future__ import annotations

from functools import cache

import sympy as sp

# One direction i of the isotropic specialization: s = s_i, and the scalar noise/penalty constants.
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
