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


def contraction_rate(kappa, t):
    return (kappa * (1 - t) * (-1) + t * 1) / (kappa * (1 - t) ** 2 + t**2)


def gaussian_velocity(x, t, mu, sigma2):
    var_t = (1 - t) ** 2 + t**2 * sigma2
    return mu + (t * sigma2 - (1 - t)) / var_t * (x - t * mu)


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
        lc.check_contraction_rate,
        contraction_rate,
        [
            lambda k, t: (k * (1 - t) + t) / (k * (1 - t) ** 2 + t**2),  # alpha' = +1
            lambda k, t: abs(contraction_rate(k, t)),  # the printed lemma's mistake
        ],
    ),
    (
        lc.check_gaussian_velocity,
        gaussian_velocity,
        [
            lambda x, t, mu, s2: (
                mu + (t * s2 + (1 - t)) / ((1 - t) ** 2 + t**2 * s2) * (x - t * mu)
            ),
            lambda x, t, mu, s2: mu - x,  # the t = 0 field everywhere
        ],
    ),
    (
        lc.check_log_norm,
        log_norm,
        [lambda a: np.linalg.norm(a, 2), lambda a: np.linalg.eigvals(a).real.max()],
    ),
    (
        lc.check_lemma_counterexample,
        lemma_counterexample,
        [lambda: (1.0, 0.6, 1.0), lambda: (-1.0, 0.0, 0.5), lambda: (1.0, 0.5, 0.2)],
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
        rc.check_composed_factor,
        composed_factor,
        [
            lambda s, eta, c1, c2, l1, l2: composed_factor(s, eta, 1.0, c2, l1, l2),
            lambda s, eta, c1, c2, l1, l2: (
                c2**2 / (l1 * c1**2 * s**2 + (1 + l1) * (c1**2 * eta**2 + c2**2))
            ),
        ],
    ),
    (
        rc.check_second_pass_jacobian,
        second_pass_jacobian,
        [
            lambda se, sz, c1, c2, l2: (
                second_pass_jacobian(se, sz, c1, c2, l2) / c1
            ),  # C2, not c1 C2
            lambda se, sz, c1, c2, l2: second_pass_jacobian(se, sz, c1, c2, l2)[::-1],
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


def test_references_match_the_library() -> None:
    # The hand-written references above agree with the library the checks use.
    assert np.isclose(contraction_rate(2.0, 0.3), lb.contraction_rate(2.0, 0.3))
    p = rs.random_problem(np.random.default_rng(0), 3)
    assert np.allclose(
        second_pass_jacobian(p.sigma_eta, p.sigma_z, p.c1, p.c2, 0.2),
        rs.second_pass_input_jacobian(p, 0.2),
    )
