"""Checks for the exercises of ``tutorial/04_lipschitz_bound.ipynb``.

Each check compares a student's function with the reference in :mod:`theory.lipschitz_bound` on
fixed random inputs and raises ``AssertionError`` with a hint when they disagree.
"""

from collections.abc import Callable

import numpy as np
import scipy.integrate

from theory import lipschitz_bound as lb

from .guard import Against, call_without

#: what each check grades against (the answer may not reach it: ``guard.call_without``)
#: the library's (linear-interpolant) rate, and the check's own trigonometric references
RATE = Against("theory.lipschitz_bound.contraction_rate", "tutorial.checks.lipschitz.trig_rate")
VELOCITY = Against("tutorial.checks.lipschitz.trig_field")  # with trig, the helper it uses
LOG_NORM = Against("theory.lipschitz_bound.log_norm")  # defined in lipschitz_bound.numerics
#: the quadrature it is checked against, and numerical integration (the exercise forbids it)
VIOLATION = Against(
    "tutorial.checks.lipschitz._violation_quad", forbid=("scipy.integrate.*", "numpy.trapezoid")
)


def _inputs(seed: int, n: int = 50) -> tuple[np.ndarray, np.ndarray]:
    rng = np.random.default_rng(seed)
    return np.exp(rng.uniform(np.log(0.01), np.log(100), n)), rng.uniform(0.0, 1.0, n)


def trig(t):
    """The trigonometric interpolant's coefficients at ``t`` in the appendix's order
    (alpha, alpha', beta, beta'): I_t = cos(pi t / 2) a_0 + sin(pi t / 2) a_1, i.e. the noise
    coefficient sigma_t and the signal coefficient alpha_t of the course's notation
    (a_0 = z, a_1 = a; tutorial/README.md, "Notation")."""
    h = np.pi / 2
    return np.cos(h * t), -h * np.sin(h * t), np.sin(h * t), h * np.cos(h * t)


def trig_rate(kappa, t):
    """d/dx b*_t for N(mu, 1/kappa) under the trigonometric interpolant: the slope
    Cov(dI_t/dt, I_t) / Var(I_t) of the affine conditional expectation, times kappa above and
    below."""
    al, dal, be, dbe = trig(t)
    return (kappa * al * dal + be * dbe) / (kappa * al**2 + be**2)


def trig_field(x, t, mu, sigma2):
    """b*_t(x) = E[dI_t/dt | I_t = x] for a_1 ~ N(mu, sigma2), a_0 ~ N(0, 1) under the
    trigonometric interpolant: E[V] + Cov(V, I) / Var(I) (x - E[I]) for the Gaussian pair."""
    al, dal, be, dbe = trig(t)
    return dbe * mu + (al * dal + be * dbe * sigma2) / (al**2 + be**2 * sigma2) * (x - be * mu)


def check_trig_contraction_rate(contraction_rate: Callable[[float, float], float]) -> None:
    """``contraction_rate(kappa, t)``: d/dx b*_t for the target N(mu, 1/kappa) under the
    trigonometric interpolant I_t = cos(pi t/2) a_0 + sin(pi t/2) a_1 (a_0 ~ N(0, 1)). Checked
    against the closed form ``trig_rate``."""
    kappas, ts = _inputs(0)
    ts = np.clip(ts, 0.01, 0.99)
    for k, t in zip(kappas, ts, strict=True):
        got = float(
            call_without(contraction_rate, RATE, float(k), float(t), what="contraction_rate")
        )
        slope = trig_rate(k, t)
        if np.isclose(got, float(lb.contraction_rate(k, t)), rtol=1e-6) and not np.isclose(
            got, slope, rtol=1e-6
        ):
            raise AssertionError(
                "that is the linear interpolant's rate; redo the derivation with the noise "
                "coefficient sigma_t = cos(pi t / 2) and the signal coefficient "
                "alpha_t = sin(pi t / 2)"
            )
        assert np.isclose(got, slope, rtol=1e-8, atol=1e-10), (
            f"f(kappa={k:.3g}, t={t:.3g}) = {got:.6g}, expected {slope:.6g}. The slope of an "
            "affine conditional expectation is Cov(dI_t/dt, I_t) / Var(I_t)."
        )


def check_trig_gaussian_velocity(
    gaussian_velocity: Callable[[float, float, float, float], float],
) -> None:
    """``gaussian_velocity(x, t, mu, sigma2)``: b*_t(x) = E[d/dt I_t | I_t = x] for
    a_1 ~ N(mu, sigma2), a_0 ~ N(0, 1), I_t = cos(pi t/2) a_0 + sin(pi t/2) a_1, checked against
    a Monte Carlo estimate of the conditional expectation."""
    rng = np.random.default_rng(1)
    for _ in range(30):
        x, mu = rng.normal(0, 1.5, 2)
        t = float(rng.uniform(0.05, 0.95))
        sigma2 = float(np.exp(rng.uniform(np.log(0.05), np.log(20))))
        want = trig_field(x, t, mu, sigma2)
        args = (float(x), t, float(mu), sigma2)
        got = float(call_without(gaussian_velocity, VELOCITY, *args, what="gaussian_velocity"))
        lin = mu + (t * sigma2 - (1 - t)) / ((1 - t) ** 2 + t**2 * sigma2) * (x - t * mu)
        if np.isclose(got, lin, rtol=1e-6) and not np.isclose(got, want, rtol=1e-6):
            raise AssertionError(
                "that is the linear interpolant's field; use sigma_t = cos(pi t / 2) on "
                "z = a_0 and alpha_t = sin(pi t / 2) on a = a_1"
            )
        assert np.isclose(got, want, rtol=1e-8, atol=1e-10), (
            f"b*_t(x={x:.3g}) with t={t:.3g}, mu={mu:.3g}, sigma2={sigma2:.3g}: got {got:.6g}, "
            f"expected {want:.6g}. Hint: E[V | I = x] = E[V] + Cov(V, I) / Var(I) (x - E[I]) "
            "for jointly Gaussian V = dI_t/dt and I = I_t."
        )
    # the closed form above is itself a conditional expectation: confirm it by Monte Carlo
    gen = np.random.default_rng(7)
    t, mu, sigma2 = 0.6, 0.4, 0.5
    al, dal, be, dbe = trig(t)
    a0, a1 = gen.standard_normal(400_000), mu + np.sqrt(sigma2) * gen.standard_normal(400_000)
    i_t, v = al * a0 + be * a1, dal * a0 + dbe * a1
    near = np.abs(i_t - 0.3) < 0.02
    got = float(
        call_without(gaussian_velocity, VELOCITY, 0.3, t, mu, sigma2, what="gaussian_velocity")
    )
    assert abs(v[near].mean() - got) < 0.05, (
        f"Monte Carlo E[dI/dt | I_t = 0.3] = {v[near].mean():.3f}, your field gives {got:.3f}"
    )


def check_log_norm(log_norm: Callable[[np.ndarray], float]) -> None:
    """``log_norm(A)``: the logarithmic 2-norm mu_2(A) = lambda_max((A + A^T)/2) of a square A."""
    rng = np.random.default_rng(2)
    for d in (1, 2, 3, 5):
        for _ in range(10):
            a = rng.standard_normal((d, d)) * rng.uniform(0.1, 3.0)
            got = float(call_without(log_norm, LOG_NORM, a, what="log_norm"))
            want = float(lb.log_norm(a))
            hint = ""
            if np.isclose(got, float(lb.op_norm(a))):
                hint = " That is the operator norm, which is >= |every eigenvalue|."
            elif np.isclose(got, float(np.linalg.eigvals(a).real.max())):
                hint = " That is the spectral abscissa; mu_2 uses the symmetric part of A."
            assert np.isclose(got, want, rtol=1e-9, atol=1e-12), (
                f"mu_2 = {want:.6g}, got {got:.6g}.{hint}"
            )
    assert float(call_without(log_norm, LOG_NORM, -np.eye(2), what="log_norm")) < 0, (
        "mu_2(-I) = -1: a log norm can be negative"
    )


def _violation_quad(kappa: float, s: float, t: float) -> float:
    lhs = scipy.integrate.quad(
        lambda u: abs(lb.contraction_rate(kappa, u)), s, t, limit=200, points=[kappa / (1 + kappa)]
    )[0]
    return lhs - float(np.log(lb.time_weight(kappa, s, t)))


def check_lemma_violation(violation: Callable[[float, float, float], float]) -> None:
    """``violation(kappa, s, t)``: the closed form of int_s^t |f(kappa, u)| du -
    log sqrt((k(1-t)^2+t^2)/(k(1-s)^2+s^2)), by how much the printed lemma fails for the scalar
    Gaussian N(mu, 1/kappa) (0 where it holds). Checked against numerical quadrature."""
    rng = np.random.default_rng(3)
    cases = [(1.0, 0.0, 1.0), (1.0, 0.6, 1.0), (4.0, 0.1, 0.3), (0.25, 0.0, 0.1)]
    for _ in range(40):
        kappa = float(np.exp(rng.uniform(np.log(0.05), np.log(50))))
        s, t = sorted(rng.uniform(0, 1, 2))
        cases.append((kappa, float(s), float(t)))
    for kappa, s, t in cases:
        want = _violation_quad(kappa, s, t)
        got = float(call_without(violation, VIOLATION, kappa, s, t, what="violation"))
        assert np.isclose(got, want, rtol=1e-6, atol=1e-8), (
            f"kappa={kappa:.3g}, s={s:.3g}, t={t:.3g} (f changes sign at u0 = "
            f"{kappa / (1 + kappa):.3g}): quadrature gives {want:.6g}, you {got:.6g}. Split "
            "[s, t] where f < 0 and where f > 0; f is the derivative of log sqrt(D(u)), "
            "D(u) = kappa (1-u)^2 + u^2. Three cases: t <= u0, s < u0 < t, s >= u0."
        )
