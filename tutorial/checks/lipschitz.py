"""Checks for the exercises of ``tutorial/04_lipschitz_bound.ipynb``.

Each check compares a student's function with the reference in :mod:`theory.lipschitz_bound` on
fixed random inputs and raises ``AssertionError`` with a hint when they disagree.
"""

from collections.abc import Callable

import numpy as np
import scipy.integrate

from theory import lipschitz_bound as lb


def _inputs(seed: int, n: int = 50) -> tuple[np.ndarray, np.ndarray]:
    rng = np.random.default_rng(seed)
    return np.exp(rng.uniform(np.log(0.01), np.log(100), n)), rng.uniform(0.0, 1.0, n)


def check_contraction_rate(contraction_rate: Callable[[float, float], float]) -> None:
    """``contraction_rate(kappa, t)`` = (kappa a a' + b b')/(kappa a^2 + b^2), a = 1 - t, b = t."""
    kappas, ts = _inputs(0)
    for k, t in zip(kappas, ts, strict=True):
        got = float(contraction_rate(float(k), float(t)))
        want = float(lb.contraction_rate(k, t))
        assert np.isclose(got, want, rtol=1e-9, atol=1e-12), (
            f"f(kappa={k:.3g}, t={t:.3g}) = {got:.6g}, expected {want:.6g}. Remember alpha_t = "
            "1 - t is the noise coefficient, so alpha'_t = -1 and beta'_t = +1."
        )
    assert np.isclose(float(contraction_rate(3.0, 0.0)), -1.0), "at t = 0 every target gives -1"


def check_gaussian_velocity(
    gaussian_velocity: Callable[[float, float, float, float], float],
) -> None:
    """``gaussian_velocity(x, t, mu, sigma2)``: b*_t(x) for a_1 ~ N(mu, sigma2), a_0 ~ N(0, 1)."""
    rng = np.random.default_rng(1)
    for _ in range(50):
        x, mu = rng.normal(0, 2, 2)
        t = float(rng.uniform(0.0, 1.0))
        sigma2 = float(np.exp(rng.uniform(np.log(0.01), np.log(100))))
        g = lb.LocalGaussian(
            mu=np.array([[mu]]),
            dmu=np.zeros((1, 1, 1)),
            sigma=np.array([[[sigma2]]]),
            dsigma=np.zeros((1, 1, 1, 1)),
            kappa=np.array([1 / sigma2]),
        )
        want = float(lb.gaussian_field(g, np.array([[x]]), t)[0][0, 0])
        got = float(gaussian_velocity(float(x), t, float(mu), sigma2))
        assert np.isclose(got, want, rtol=1e-8, atol=1e-10), (
            f"b*_t(x={x:.3g}) with t={t:.3g}, mu={mu:.3g}, sigma2={sigma2:.3g}: got {got:.6g}, "
            f"expected {want:.6g}. Hint: I_t ~ N(t mu, (1-t)^2 + t^2 sigma2) and "
            "Cov(a_1 - a_0, I_t) = t sigma2 - (1 - t)."
        )


def check_log_norm(log_norm: Callable[[np.ndarray], float]) -> None:
    """``log_norm(A)``: the logarithmic 2-norm mu_2(A) = lambda_max((A + A^T)/2) of a square A."""
    rng = np.random.default_rng(2)
    for d in (1, 2, 3, 5):
        for _ in range(10):
            a = rng.standard_normal((d, d)) * rng.uniform(0.1, 3.0)
            got = float(log_norm(a))
            want = float(lb.log_norm(a))
            hint = ""
            if np.isclose(got, float(lb.op_norm(a))):
                hint = " That is the operator norm, which is >= |every eigenvalue|."
            elif np.isclose(got, float(np.linalg.eigvals(a).real.max())):
                hint = " That is the spectral abscissa; mu_2 uses the symmetric part of A."
            assert np.isclose(got, want, rtol=1e-9, atol=1e-12), (
                f"mu_2 = {want:.6g}, got {got:.6g}.{hint}"
            )
    assert float(log_norm(-np.eye(2))) < 0, "mu_2(-I) = -1: a log norm can be negative"


def check_lemma_counterexample(counterexample: Callable[[], tuple[float, float, float]]) -> None:
    """``counterexample()`` returns (kappa, s, t) at which the printed lemma fails for the scalar
    Gaussian N(mu, 1/kappa): int_s^t |f(kappa, u)| du > log sqrt((k(1-t)^2+t^2)/(k(1-s)^2+s^2))."""
    kappa, s, t = (float(v) for v in counterexample())
    assert kappa > 0, "kappa-log-concavity needs kappa > 0"
    assert 0.0 <= s < t <= 1.0, "need 0 <= s < t <= 1"
    # For a scalar Gaussian d/dx b*_t = f(kappa, t) exactly, so ||A_t||_op = |f(kappa, t)|.
    lhs = scipy.integrate.quad(lambda u: abs(lb.contraction_rate(kappa, u)), s, t, limit=200)[0]
    rhs = float(np.log(lb.time_weight(kappa, s, t)))
    assert lhs > rhs + 1e-9, (
        f"at kappa={kappa:g}, s={s:g}, t={t:g}: LHS = {lhs:.6g} <= RHS = {rhs:.6g}, so the lemma "
        "holds there. Look where f(kappa, u) < 0, i.e. u < kappa/(1 + kappa)."
    )
