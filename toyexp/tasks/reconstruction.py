"""Scalar reconstruction from 50 samples (claim A3, appendix "Toy experiments").

Data. f(c) = sin(2 c + 0.3) + cos(5 c + 0.7) + sin(11 c + 1.3): K = 3 alternating sines and
cosines with distinct frequencies and unit weights, c in [0, 1]. These are the frequencies and
phases of the authors' toy report (their first primes, phases = next prime / 10); the fastest
term has 11 / (2 pi) = 1.75 periods on [0, 1], so 50 evenly spaced training points resolve it
(about 28 points per period). Evaluation: 2000 evenly spaced c in [0, 1]. Nothing is random:
``seed`` is accepted for the common interface and unused.

Metrics (``evaluate``): ``l1`` = mean |f_hat - f| and ``l2`` = sqrt(mean (f_hat - f)^2) over
the evaluation grid (the authors' definitions; the paper's best figure, 0.003197, is such an
``l2``).
"""

import torch

from ..plumbing import files
from ._common import (
    REPORT_MATCHES,
    STANDARD_OBJECTIVES,
    Config,
    Data,
    bar_chart,
    grid,
    l1_l2,
    trig_sum,
)

NAME = "reconstruction"
CONFIGS = {
    "report": Config(
        n_train=50,
        n_eval=2000,
        steps=1000,
        full_steps=3000,
        params={"freqs": (2.0, 5.0, 11.0), "phases": (0.3, 0.7, 1.3)},
    )
}
OBJECTIVES = STANDARD_OBJECTIVES + REPORT_MATCHES
TABLE_METRICS = ("l1", "l2")
KEY_METRICS = ("l2",)
compare = None  # no curves to compare across objectives (sin_inverse has)


def target(c: torch.Tensor, config: Config) -> torch.Tensor:
    """f(c) for ``c (M, 1)``; returns ``(M, 1)``."""
    freqs = torch.tensor(config.params["freqs"])
    phases = torch.tensor(config.params["phases"])
    return trig_sum(c[:, 0], freqs, phases, torch.ones_like(freqs)).reshape(-1, 1)


def make_data(seed: int = 0, config: Config = CONFIGS["report"]) -> Data:
    """50 evenly spaced training c, 2000 evenly spaced evaluation c (deterministic)."""
    c, c_eval = grid(0.0, 1.0, config.n_train), grid(0.0, 1.0, config.n_eval)
    return Data(c, target(c, config), c_eval, target(c_eval, config), info={"config": config})


def evaluate(pred: torch.Tensor, data: Data, std: torch.Tensor | None = None) -> dict:
    """``l1`` and ``l2`` of ``pred (M, 1)`` against the truth (``std`` is unused)."""
    return l1_l2(pred, data.eval_act)


def describe(data: Data) -> str:
    freqs = data.info["config"].params["freqs"]
    return (
        f"f(c) = sum of 3 sin/cos, frequencies {freqs} rad per unit c, "
        f"{len(data.train_obs)} training points, target rms "
        f"{data.eval_act.square().mean().sqrt():.3f}"
    )


CURVES = ("regression", "flow@9", "flow@9:zero", "straight_flow", "mip", "mip@1")


def plot(preds: dict[str, dict], data: Data, summary: list[dict], path=None):
    """Truth, training points and the predictions of a few objectives; error |f_hat - f|
    along c; and the L2 error of every objective (mean ± std over seeds, or one seed's value)."""
    import matplotlib.pyplot as plt

    c = data.eval_obs[:, 0]
    fig, axes = plt.subplots(1, 3, figsize=(14, 3.8))
    axes[0].plot(c, data.eval_act[:, 0], color="k", lw=2, label="truth")
    axes[0].scatter(data.train_obs[:, 0], data.train_act[:, 0], s=8, color="tab:red", zorder=3)
    for label in CURVES:
        if label in preds:
            pred = preds[label]["pred"][:, 0]
            axes[0].plot(c, pred, lw=1, label=label)
            axes[1].plot(c, (pred - data.eval_act[:, 0]).abs(), lw=0.8, label=label)
    axes[0].set_title("f(c) and predictions (one seed)")
    axes[0].legend(fontsize=7)
    axes[1].set_yscale("log")
    axes[1].set_title("|f_hat(c) - f(c)|")
    axes[0].set(xlabel="c (observation)", ylabel="f(c) (action)")
    axes[1].set(xlabel="c (observation)", ylabel="absolute error")
    bar_chart(axes[2], summary, "l2")
    fig.tight_layout()
    if path is not None:
        files.save_figure(fig, path, dpi=80)
    return fig
