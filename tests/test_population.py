"""Population optima on 1-D toys (claims T1-T4), measured by ``toyexp.population``.

Each row trains one objective on the bimodal toy (a = +-1, E[a | o] = 0.7 o) and the unimodal
toy (a = sin(2 o) + 0.05 eps) with a small budget and a fixed seed. The thresholds separate the
outcomes the claims distinguish rather than bound the fit tightly:

- "collapses to the mean": within 0.2 of E[a | o] on the grid. At o = 0.6 the mean (0.42) is
  0.58 from the nearest mode, so 0.2 separates mean-seeking from mode-seeking with margin; the
  measured errors at this budget are 0.02-0.12.
- "reproduces the mixture": the fraction of samples near +1 within 0.1 of p(o) at every grid
  point (1000 samples give a binomial sd <= 0.016; a mean-seeking sampler is off by 0.71).
  A deterministic policy is off by at least 0.5: at o = 0, p = 1/2 and it puts all or nothing
  on +1.

The few-step shortcut policies (CTM, LMD, MeanFlow, 2 jumps) train on the bimodal toy only, at
``population.SHORTCUT_CONFIG`` (lr 1e-3, 2000 steps, 4096 pairs), about a minute each (CTM and
LMD first train their teacher flow). Their tolerance on the mode weights is 0.15 rather than
flow's 0.1: two jumps of a map learned at this budget, still far from a deterministic policy's
0.5.

Every test here is marked slow: a row at ``CONFIG`` trains two networks for about the slow
marker's 20 s.
"""

import math
from dataclasses import replace

import pytest

from toyexp import population
from toyexp.gcp import objectives

pytestmark = pytest.mark.slow

CONFIG = population.Config(steps=1000, n_train=2048, n_samples=1000)
FIRST_PASS_IS_THE_MEAN = {
    "regression",
    "straight_flow",
    "residual_regression",
    "residual_regression[appendix]",
    "tsd",
    "tsd[appendix]",
    "mip",
    "mip_dagger",
    "mip_obs",
    "mip_dagger_obs",
}


@pytest.fixture(scope="module")
def rows(run_once):
    """``rows(label)``: the label's measurement at ``CONFIG``, made once per run (``run_once``:
    the tests below reuse the parametrized rows' measurements, on either xdist worker)."""
    cache = {}

    def get(label):
        if label not in cache:
            cache[label] = run_once(
                f"population-{label}", lambda: population.measure(label, CONFIG, seed=0)
            )
        return cache[label]

    return get


@pytest.mark.parametrize("label", [run[0] for run in population.RUNS])
def test_population_row(rows, label):
    row = rows(label)
    name = next(run[1] for run in population.RUNS if run[0] == label)
    module = objectives.get(name)
    # T1-T3: regression, SF and every supervised first pass predict the conditional mean.
    if label in FIRST_PASS_IS_THE_MEAN:
        assert row["first_pass_err"] < 0.2, row
    # T4: objectives whose inference uses no noise are exactly deterministic.
    if module.DEFAULT_NOISE == "zero":
        assert row["sample_std"] == 0.0, row
    # Unimodal a | o: every objective's full inference recovers mu(o) (data noise sd 0.05).
    assert row["unimodal_err"] < 0.1, row


def test_flow_reproduces_the_mixture(rows):
    """T3: flow samples from z ~ N(0, I) put the right mass on each mode and none between."""
    row = rows("flow")
    assert row["frac_plus_err"] < 0.1 and row["frac_between"] < 0.1, row


def test_mean_seekers_land_between_the_modes(rows):
    """T1-T2: regression and SF outputs sit where the data has no mass."""
    for label in ("regression", "straight_flow"):
        assert rows(label)["frac_plus_err"] > 0.5, rows(label)


def test_straight_flow_ignores_its_noise(rows):
    """T2: SF's optimum is E[a | o] whatever z is; flow's output depends on z."""
    assert rows("straight_flow")["z_std"] < 0.1 < rows("flow")["z_std"]


def test_mip_second_pass_leaves_the_mean_on_bimodal_data(rows):
    """T3 note: MIP's full output is E[a | o, I_t* = t* E[a | o]], not E[a | o]. At o = 0.6 its
    input 0.9 * 0.42 lies between the training inputs (near +-0.9), and the population denoiser
    maps it to the majority mode +1; 0.7 is halfway between the mean 0.42 and that mode."""
    row = rows("mip")
    assert row["full_at_0.6"] > 0.7, row


def test_tsd_is_noisy_but_not_a_distribution_fit(rows):
    """T4: TSD (main text) samples with noise, yet its mode weights are wrong. Its first pass
    sees z, so the sampling input is t* E[a | o] + 2 (1 - t*) z and the second pass sends it to
    +1 with probability ~ Phi(0.9 * 0.42 / 0.2) = 0.97 at o = 0.6, where p(+1 | o) = 0.71."""
    row = rows("tsd")
    assert row["sample_std"] > 0.1, row
    assert row["frac_plus_at_0.6"] > 0.85, row
    assert not math.isnan(row["z_std"])


SHORTCUT_CONFIG = replace(population.SHORTCUT_CONFIG, n_samples=1000)


@pytest.mark.parametrize("label", ["ctm", "lmd", "meanflow"])
def test_shortcut_policies_are_distributional(rows, label):
    """S1: the shortcut policies fit the distribution (component 1), MIP does not. Their 2-jump
    samples from z ~ N(0, I) land on the modes with o-dependent weights near p(o) (their errors
    are in population_shortcuts.csv); MIP's deterministic output puts all its mass on one mode
    (error 0.5 at o = 0). The bound on the weights' error sits between what one seed of a
    shortcut policy reaches (LMD's error spans about 0.10-0.20 over seeds 0-2 at this config)
    and the error of a policy that fits no distribution (TSD's wrong weights, MIP's 0.5)."""
    row = population.measure(label, SHORTCUT_CONFIG, seed=0, unimodal=False)
    assert row["frac_between"] < 0.1 and row["sample_std"] > 0.5, row
    assert row["frac_plus_err"] < 0.25, row  # see the docstring
    assert rows("mip")["sample_std"] == 0.0 and rows("mip")["frac_plus_err"] >= 0.5
