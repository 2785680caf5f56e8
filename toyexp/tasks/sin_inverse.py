"""sin(1/x): can iterative computation express a high-Lipschitz map? (claim E1, Section 3.2)

Data. y = sin(1/x) with x ~ U[-1, 1] and |x| clipped to at least 1e-4 (x = 0 maps to +1e-4),
N = 1024 training pairs (obs = x, act = y), drawn from a generator seeded by ``seed``. The
evaluation grid is 2001 evenly spaced x in [-1, 1], clipped the same way (spacing 1e-3).
The network is a 4-block ``ConditionalMLP``, 64 wide, with ``cond="concat"`` by default: the
paper's "4-layer MLP" takes its inputs at the bottom, like concatenation. (With FiLM the
read-outs that feed the network a constant action input, regression, SF and MIP's first pass,
start as almost linear functions of x and are still a straight line after 1000 steps, while
flow is not; ``--cond film`` or ``both`` shows it.)

Metrics (``evaluate``), on the evaluation grid, for a prediction y_hat(x):

- ``mse_high``: mean of (y_hat - y)^2 over the high-frequency band |x| < 0.1, where sin(1/x)
  completes about 1600 periods against about 94 training points (only its outer part,
  0.03 < |x| < 0.1 with ~4 periods, is resolved by the data); ``mse_smooth``: the same over the
  smooth band |x| > 0.3 (under one period in all); ``mse_all``: over the whole grid.
- ``lipschitz``: the empirical Lipschitz constant max_k |y_hat(x_{k+1}) - y_hat(x_k)| /
  (x_{k+1} - x_k) over consecutive grid points. The truth scores about 1.6e3 on this grid (its
  slope is bounded only by the grid); a fit that averages the oscillation stays far below it;
  a read-out with fresh noise at every x scores high because of the noise, not because it
  tracks the oscillation.
- ``std_high``, ``std_smooth``: for a ``:mean`` read-out (the average over ``n_draws`` z),
  the per-x standard deviation over z averaged over each band; NaN for other read-outs.

``compare`` adds the paper's key comparison: the distance between two curves relative to their
error against the truth, per band, ``rms(a - b) / (rms(a - y) + rms(b - y)) * 2``. A value far
below 1 means the two curves agree with each other much better than either agrees with the
truth: they are the same mean-seeking curve. Pairs: flow from z = 0 vs regression, flow
averaged over z vs regression, and, as the yardstick for "the same curve", regression vs
regression trained with the next seed.
"""

import torch

from ..plumbing import files
from ._common import Config, Data, grid, seeds_label

NAME = "sin_inverse"
CONFIGS = {
    "paper": Config(
        n_train=1024,
        n_eval=2001,
        hidden=64,
        depth=4,
        steps=1000,
        full_steps=5000,
        batch_size=256,
        lr=1e-3,
        conds=("concat",),
        n_draws=32,
        params={"clip": 1e-4, "high_band": 0.1, "smooth_band": 0.3},
    )
}
OBJECTIVES = (
    "regression",
    "flow@9:zero",
    "flow@9",
    "flow@9:mean",
    "straight_flow",
    "mip",
    "mip@1",
)
TABLE_METRICS = ("mse_high", "mse_smooth", "lipschitz", "std_high", "std_smooth")
KEY_METRICS = ("mse_high", "mse_smooth")
PAIRS = (("flow@9:zero", "regression"), ("flow@9:mean", "regression"))


def clip(x: torch.Tensor, low: float) -> torch.Tensor:
    """sign(x) * max(|x|, low), with sign(0) = +1."""
    sign = torch.where(x < 0, -1.0, 1.0)
    return sign * x.abs().clamp_min(low)


def truth(x: torch.Tensor) -> torch.Tensor:
    """sin(1/x) in double precision (1/x reaches 1e4), returned as float32."""
    return torch.sin(1.0 / x.double()).float()


def make_data(seed: int = 0, config: Config = CONFIGS["paper"]) -> Data:
    """1024 random training x (seeded) and the fixed 2001-point evaluation grid."""
    gen = torch.Generator().manual_seed(seed)
    low = config.params["clip"]
    x = clip(2 * torch.rand(config.n_train, 1, generator=gen) - 1, low)
    x_eval = clip(grid(-1.0, 1.0, config.n_eval), low)
    return Data(x, truth(x), x_eval, truth(x_eval), info={"config": config})


def bands(data: Data) -> dict[str, torch.Tensor]:
    """Boolean masks ``(M,)`` of the high-frequency, smooth and whole evaluation grid."""
    x = data.eval_obs[:, 0].abs()
    params = data.info["config"].params
    return {
        "high": x < params["high_band"],
        "smooth": x > params["smooth_band"],
        "all": torch.ones_like(x, dtype=torch.bool),
    }


def lipschitz(pred: torch.Tensor, x: torch.Tensor) -> float:
    """max over consecutive points of |delta pred| / |delta x|; ``pred``, ``x`` are ``(M, 1)``."""
    slopes = (pred[1:, 0] - pred[:-1, 0]).double().abs() / (x[1:, 0] - x[:-1, 0]).double().abs()
    return slopes.max().item()


def evaluate(pred: torch.Tensor, data: Data, std: torch.Tensor | None = None) -> dict:
    """The metrics of the module docstring for ``pred (M, 1)`` (``std (M, 1)`` if drawn)."""
    masks = bands(data)
    sq = (pred - data.eval_act).double().square()[:, 0]
    out = {f"mse_{band}": sq[mask].mean().item() for band, mask in masks.items()}
    out["lipschitz"] = lipschitz(pred, data.eval_obs)
    for band in ("high", "smooth"):
        out[f"std_{band}"] = float("nan") if std is None else std[masks[band], 0].mean().item()
    return out


def relative_distance(a: torch.Tensor, b: torch.Tensor, y: torch.Tensor, mask) -> float:
    """rms(a - b) / mean(rms(a - y), rms(b - y)) over ``mask``."""

    def rms(v):
        return v[mask].double().square().mean().sqrt().item()

    return rms(a - b) / (0.5 * (rms(a - y) + rms(b - y)))


def compare(preds: dict[int, dict[str, torch.Tensor]], data: Data) -> list[dict]:
    """Curve distances per seed: ``preds[seed][label]`` is a ``(M, 1)`` prediction.

    Returns rows ``{"pair", "seed", "rel_high", "rel_smooth", "rel_all"}`` for each pair of
    ``PAIRS`` present and for regression vs regression of the next seed (needs two seeds).
    """
    masks = bands(data)
    y = data.eval_act
    seeds = sorted(preds)
    rows = []

    def row(pair, seed, a, b):
        rel = {f"rel_{k}": relative_distance(a, b, y, m) for k, m in masks.items()}
        return {"pair": pair, "seed": seed, **rel}

    for seed in seeds:
        for first, second in PAIRS:
            if first in preds[seed] and second in preds[seed]:
                pair = f"{first} vs {second}"
                rows.append(row(pair, seed, preds[seed][first], preds[seed][second]))
    # Each seed against the next, cyclically (one pair when there are only two seeds).
    cyclic = list(zip(seeds, seeds[1:] + seeds[:1], strict=True))
    if len(seeds) > 1:
        for seed, other in cyclic[: len(seeds) if len(seeds) > 2 else 1]:
            if "regression" in preds[seed] and "regression" in preds[other]:
                pair = "regression vs regression (next seed)"
                rows.append(row(pair, seed, preds[seed]["regression"], preds[other]["regression"]))
    return rows


def describe(data: Data) -> str:
    n_high = int((data.train_obs.abs() < data.info["config"].params["high_band"]).sum())
    return (
        f"y = sin(1/x), {len(data.train_obs)} training points ({n_high} with |x| < 0.1), "
        f"{len(data.eval_obs)}-point grid; truth's grid Lipschitz "
        f"{lipschitz(data.eval_act, data.eval_obs):.0f}"
    )


PANELS = (
    ("regression", "regression"),
    ("flow@9:zero", "flow, z = 0"),
    ("flow@9", "flow, one z per x"),
    ("mip", "MIP"),
)


def plot(preds: dict[str, dict], data: Data, summary: list[dict], path=None):
    """The paper's five panels (truth, regression, flow z = 0, flow stochastic, MIP) and a
    sixth with the band MSEs of every read-out.

    ``preds[label] = {"pred": (M, 1), "std": (M, 1) or None}`` for one seed; ``summary`` holds
    the runner's mean/std rows. Returns the figure (saved to ``path`` if given).
    """
    import matplotlib.pyplot as plt

    x = data.eval_obs[:, 0]
    fig, axes = plt.subplots(2, 3, figsize=(13, 6.5), sharex=False)
    axes = axes.ravel()
    axes[0].plot(x, data.eval_act[:, 0], lw=0.4, color="k")
    axes[0].scatter(data.train_obs[:, 0], data.train_act[:, 0], s=2, color="tab:red", zorder=3)
    axes[0].set_title("truth sin(1/x) and the 1024 training points")
    for ax, (label, title) in zip(axes[1:5], PANELS, strict=True):
        ax.plot(x, data.eval_act[:, 0], lw=0.3, color="0.75")
        if label not in preds:
            ax.set_title(f"{title}: not run")
            continue
        pred = preds[label]["pred"][:, 0]
        if label == "flow@9":
            ax.scatter(x, pred, s=0.5, color="tab:blue", label="one z per x")
            mean = preds.get("flow@9:mean")
            if mean is not None:
                m, s = mean["pred"][:, 0], mean["std"][:, 0]
                ax.plot(x, m, color="tab:orange", lw=1, label="mean over z")
                ax.fill_between(x, m - s, m + s, color="tab:orange", alpha=0.3, label="± std")
            ax.legend(loc="lower left", fontsize=7)
        else:
            ax.plot(x, pred, color="tab:blue", lw=1)
        ax.set_title(title)
    for ax in axes[:5]:
        ax.set_ylim(-1.6, 1.6)
        ax.set_xlabel("x (observation)")
        ax.set_ylabel("y (action)")
        ax.axvspan(-0.1, 0.1, color="tab:red", alpha=0.06)
    rows = [r for r in summary if not r["objective"].startswith("ref:")]
    labels = [r["objective"] for r in rows]
    pos = torch.arange(len(rows)).float()
    for offset, key in ((-0.2, "mse_high"), (0.2, "mse_smooth")):
        axes[5].bar(
            pos + offset,
            [r[f"{key}_mean"] for r in rows],
            width=0.4,
            yerr=[r[f"{key}_std"] if r.get("n", 2) > 1 else 0.0 for r in rows],
            label=key,
        )
    axes[5].set_yscale("log")
    axes[5].set_xticks(pos, labels, rotation=60, ha="right", fontsize=7)
    axes[5].set_ylabel("mean squared error")
    axes[5].set_title(f"MSE per band ({seeds_label(rows)})")
    axes[5].legend(fontsize=7)
    fig.suptitle("sin(1/x): shaded band |x| < 0.1 is the high-frequency region")
    fig.tight_layout()
    if path is not None:
        files.save_figure(fig, path, dpi=80)
    return fig
