"""Checks for the exercises of ``tutorial/02_expressivity.ipynb`` (claim E1, sin(1/x)).

Each check calls the student's function on inputs it builds itself and compares the answer
with the library (``toyexp.tasks.sin_inverse``) or with an independent numerical reference.
"""

import math

import torch

from toyexp.tasks import sin_inverse

from .guard import Against, call_without

#: what each check grades against (the answer may not reach it: ``guard.call_without``)
BANDS = Against("toyexp.tasks.sin_inverse.evaluate", "toyexp.tasks.sin_inverse.bands")
GRID_SLOPE = Against("toyexp.tasks.sin_inverse.lipschitz")
PERIODS = Against("tutorial.checks.expressivity.zero_crossings")  # the check's own count


def _data():
    return sin_inverse.make_data(0)


def check_band_mse(band_mse) -> None:
    """``band_mse(pred (M, 1), data, low, high) -> float``: the mean squared error over the
    evaluation points with low <= |x| < high."""
    data = _data()
    gen = torch.Generator().manual_seed(3)
    pred = 0.3 * torch.randn(data.eval_act.shape, generator=gen)
    reference = sin_inverse.evaluate(pred, data)
    got_high = float(call_without(band_mse, BANDS, pred, data, 0.0, 0.1, what="band_mse"))
    assert math.isclose(got_high, reference["mse_high"], rel_tol=1e-4), (
        f"band_mse(pred, data, 0, 0.1) = {got_high:.5f}, expected {reference['mse_high']:.5f}. "
        "Select the points with |x| < 0.1 (data.eval_obs), then average (pred - truth)^2."
    )
    got_smooth = float(call_without(band_mse, BANDS, pred, data, 0.3, math.inf, what="band_mse"))
    assert math.isclose(got_smooth, reference["mse_smooth"], rel_tol=1e-4), (
        f"band_mse(pred, data, 0.3, inf) = {got_smooth:.5f}, expected "
        f"{reference['mse_smooth']:.5f}. Is the band low <= |x| < high, on the absolute value?"
    )


def check_empirical_lipschitz(empirical_lipschitz) -> None:
    """``empirical_lipschitz(y (M, 1), x (M, 1)) -> float``: the largest slope between
    consecutive grid points."""
    x = torch.linspace(-1, 1, 11).reshape(-1, 1)
    y = torch.zeros_like(x)
    y[6] = 0.5  # a spike of height 0.5 over spacing 0.2: slope 2.5 either side
    got = float(call_without(empirical_lipschitz, GRID_SLOPE, y, x, what="empirical_lipschitz"))
    assert math.isclose(got, 2.5, rel_tol=1e-5), (
        f"a spike of 0.5 on a grid of spacing 0.2 has slope 2.5, got {got:.4f}. "
        "Use |y[k+1] - y[k]| / |x[k+1] - x[k]| and take the maximum."
    )
    data = _data()
    want = sin_inverse.lipschitz(data.eval_act, data.eval_obs)
    args = (data.eval_act, data.eval_obs)
    got = float(call_without(empirical_lipschitz, GRID_SLOPE, *args, what="empirical_lipschitz"))
    assert math.isclose(got, want, rel_tol=1e-4), (
        f"on the truth sin(1/x) the grid slope is {want:.1f}, got {got:.1f}"
    )


def zero_crossings(low: float, high: float) -> int:
    """How often sin(1/x) changes sign for x in [low, high], counted on a fine grid in u = 1/x
    (2e6 intervals: far more than two per period for the bands checked)."""
    fine = torch.linspace(1 / high, 1 / low, 2_000_001, dtype=torch.float64)
    return int((torch.sin(fine[1:]).sign() != torch.sin(fine[:-1]).sign()).sum().item())


def check_periods_in_band(periods_in_band) -> None:
    """``periods_in_band(low, high) -> float``: how many periods sin(1/x) completes for x in
    [low, high] (0 < low < high). Checked against a count of zero crossings (the answer may not
    count them with the check's own ``zero_crossings``)."""
    for low, high in ((0.01, 0.1), (1e-4, 0.1), (0.3, 1.0)):
        crossings = zero_crossings(low, high)
        want = crossings / 2  # two zero crossings per period
        got = float(call_without(periods_in_band, PERIODS, low, high, what="periods_in_band"))
        assert abs(got - want) <= 1.0, (
            f"periods_in_band({low}, {high}) = {got:.1f}, but sin(1/x) crosses zero "
            f"{crossings} times there (about {want:.0f} periods). Hint: with u = 1/x the "
            "function is sin(u); count the periods of sin over the u-range."
        )
