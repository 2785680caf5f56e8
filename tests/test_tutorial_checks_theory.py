"""The coursework checks of notebooks 04 (Lipschitz bound) and 05 (ridge surrogate) accept the
reference answer and reject wrong ones."""

import numpy as np
import pytest

from theory import lipschitz_bound as lb
from theory import ridge_surrogate as rs
from tutorial.checks import lipschitz as lc
from tutorial.checks import ridge as rc
from tutorial.checks import run

# --- references, written the way a student would ---------------------------------------------


def contraction_rate(kappa, t):  # linear interpolant: the library's rate
    return (kappa * (1 - t) * (-1) + t * 1) / (kappa * (1 - t) ** 2 + t**2)


def gaussian_velocity(x, t, mu, sigma2):  # linear interpolant
    var_t = (1 - t) ** 2 + t**2 * sigma2
    return mu + (t * sigma2 - (1 - t)) / var_t * (x - t * mu)


def trig_contraction_rate(kappa, t):
    h = np.pi / 2
    al, dal, be, dbe = np.cos(h * t), -h * np.sin(h * t), np.sin(h * t), h * np.cos(h * t)
    return (kappa * al * dal + be * dbe) / (kappa * al**2 + be**2)


def trig_gaussian_velocity(x, t, mu, sigma2):
    h = np.pi / 2
    al, dal, be, dbe = np.cos(h * t), -h * np.sin(h * t), np.sin(h * t), h * np.cos(h * t)
    return dbe * mu + (al * dal + be * dbe * sigma2) / (al**2 + be**2 * sigma2) * (x - be * mu)


def lemma_violation(kappa, s, t):
    def d(u):
        return kappa * (1 - u) ** 2 + u**2

    m = min(max(kappa / (1 + kappa), s), t)  # where f changes sign, clipped to [s, t]
    return float(np.log(d(s) / d(m)))


def ridge_c_factor(s, eta, c1, c2, lam1, lam2):
    def ridge_c(lam):
        c = c1 * eta**2 / (c1**2 * eta**2 + c2**2 + lam)
        return (1 - c1 * c) * s, c

    b1, _ = ridge_c(lam1)
    b2, c2_ = ridge_c(lam2)
    return (b2 + c1 * c2_ * b1) / s


def t_star_for_keep(v, keep):
    r = np.sqrt(keep / ((1 - keep) * v))
    return r / (1 + r)


def log_norm(a):
    return np.linalg.eigvalsh((a + a.T) / 2).max()


def lemma_counterexample():
    kappa = 1.0
    return kappa, 0.0, kappa / (1 + kappa)


def solve_ridge(sigma_x, sigma_ax, lam, penalty):
    d = sigma_ax.shape[0]
    reg = np.zeros(2 * d)
    reg[:d] = penalty == "B"
    reg[d:] = penalty == "C"
    psi = sigma_ax @ np.linalg.inv(sigma_x + lam * np.diag(reg))
    return psi[:, :d], psi[:, d:]


def composed_factor(s, eta, c1, c2, lam1, lam2):
    d1 = lam1 * c1**2 * s**2 + (1 + lam1) * (c1**2 * eta**2 + c2**2)
    d2 = c1**2 * eta**2 + c2**2 + lam2
    return (c2**2 + lam2 + c1**2 * eta**2 * c2**2 / d1) / d2


def second_pass_jacobian(sigma_eta, sigma_z, c1, c2, lam2):
    m = c1**2 * sigma_eta + c2**2 * sigma_z + lam2 * np.eye(len(sigma_eta))
    return c1**2 * sigma_eta @ np.linalg.inv(m)


CASES = [
    # (check, reference, wrong answers)
    (
        lc.check_trig_contraction_rate,
        trig_contraction_rate,
        [
            contraction_rate,  # the linear interpolant's rate, transcribed from the notebook
            lambda k, t: abs(trig_contraction_rate(k, t)),  # the printed lemma's mistake
        ],
    ),
    (
        lc.check_trig_gaussian_velocity,
        trig_gaussian_velocity,
        [
            gaussian_velocity,  # the linear interpolant's field
            lambda x, t, mu, s2: trig_gaussian_velocity(x, t, mu, s2) - np.pi / 2 * mu,
        ],
    ),
    (
        lc.check_log_norm,
        log_norm,
        [lambda a: np.linalg.norm(a, 2), lambda a: np.linalg.eigvals(a).real.max()],
    ),
    (
        lc.check_lemma_violation,
        lemma_violation,
        [
            # only the s < u0 < t case
            lambda k, s, t: float(
                np.log((k * (1 - s) ** 2 + s**2) / (k / (1 + k) ** 2 + (k / (1 + k)) ** 2))
            ),
            lambda k, s, t: 0.0,  # "the lemma holds"
        ],
    ),
    (
        rc.check_solve_ridge,
        solve_ridge,
        [
            lambda sx, sax, lam, pen: solve_ridge(sx, sax, lam, "C" if pen == "B" else "B"),
            lambda sx, sax, lam, pen: solve_ridge(sx, sax, 0.0, pen),
        ],
    ),
    (
        rc.check_composed_factor_ridge_c,
        ridge_c_factor,
        [
            composed_factor,  # the paper's surrogate (first pass ridge on B), as printed
            lambda s, eta, c1, c2, l1, l2: ridge_c_factor(s, eta, 1.0, c2, l1, l2),  # c1 dropped
        ],
    ),
    (
        rc.check_t_star_for_keep,
        t_star_for_keep,
        [
            lambda v, keep: keep,  # t* = keep
            lambda v, keep: 1 - t_star_for_keep(v, keep),
        ],
    ),
]


@pytest.mark.parametrize("check, reference, wrongs", CASES, ids=[c[0].__name__ for c in CASES])
def test_check_accepts_reference_and_rejects_wrong(check, reference, wrongs) -> None:
    assert run(check, reference) is True
    for wrong in wrongs:
        with pytest.raises(AssertionError):
            check(wrong)


@pytest.mark.parametrize("check", [c[0] for c in CASES], ids=[c[0].__name__ for c in CASES])
def test_untouched_stub_is_reported_not_failed(check, capsys) -> None:
    def stub(*args):
        raise NotImplementedError

    assert run(check, stub) is False
    assert "not attempted" in capsys.readouterr().out


def test_trig_references_agree_with_monte_carlo() -> None:
    # the closed-form trigonometric field is the conditional expectation it claims to be
    gen = np.random.default_rng(0)
    t, mu, s2, x = 0.3, -0.5, 2.0, 0.2
    h = np.pi / 2
    a0, a1 = gen.standard_normal(1_000_000), mu + np.sqrt(s2) * gen.standard_normal(1_000_000)
    i_t, v = np.cos(h * t) * a0 + np.sin(h * t) * a1, h * (-np.sin(h * t) * a0 + np.cos(h * t) * a1)
    near = np.abs(i_t - x) < 0.01
    assert abs(v[near].mean() - trig_gaussian_velocity(x, t, mu, s2)) < 0.03


def test_references_match_the_library() -> None:
    # The hand-written references above agree with the library the checks use.
    assert np.isclose(contraction_rate(2.0, 0.3), lb.contraction_rate(2.0, 0.3))
    assert np.isclose(lemma_violation(2.0, 0.0, 1.0), lc._violation_quad(2.0, 0.0, 1.0))
    p = rs.random_problem(np.random.default_rng(0), 3)
    assert np.allclose(
        second_pass_jacobian(p.sigma_eta, p.sigma_z, p.c1, p.c2, 0.2),
        rs.second_pass_input_jacobian(p, 0.2),
    )
