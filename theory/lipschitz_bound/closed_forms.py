"""The scalar functions of the sqrt(1 + 1/kappa) bound, and its exact (sympy) statements (claim E2).

Paper appendix "Theoretical analysis of GCP's expressivity" (``app:theory``). With the interpolant
I_t = (1 - t) a_0 + t a_1 and a kappa-log-concave target:

* :func:`contraction_rate` f(kappa, t), the one-sided bound of Theorem ``thm:Max Daniel``;
* :func:`time_weight` sqrt((kappa (1-t)^2 + t^2)/(kappa (1-s)^2 + s^2)), the weight of Theorem
  ``thm:lipschitz`` and the right-hand side of Lemma ``lemma:avg velocity bound`` (its log);
* :func:`holder_constant` sqrt(1 + 1/kappa), the constant of ``eq:holder`` and ``thm:informal``.

For a scalar Gaussian target a_1 ~ N(mu, sigma^2) every step of the argument is a closed form:
:func:`symbolic_residuals` holds (derived - claimed) for the field, the flow map, the o-derivative
of the field, the contractivity equality, the Hoelder step and the time-weighted bound, each of
which must simplify to 0; :func:`symbolic_lemma_counterexamples` holds the exact amounts by which
the scalar Gaussian violates ``lemma:avg velocity bound`` as printed, each of which must be > 0.
"""

from __future__ import annotations

from functools import cache

import numpy as np
import sympy as sp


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
# Symbolic statements (scalar Gaussian target).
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
