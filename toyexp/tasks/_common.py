"""What every toy task shares: the data container, the training config and a few metrics.

A task module (``toyexp/tasks/<name>.py``) defines ``NAME``, ``CONFIGS`` (named ``Config``
instances, the first being the default), ``OBJECTIVES`` (the runner's default objective specs
for the task), ``TABLE_METRICS`` (the columns printed by the runner), ``KEY_METRICS`` (the ones
plotted against training steps), ``make_data(seed, config)``, ``evaluate(pred, data, std=None)``
and ``plot(preds, data, summary, path)``; see ``toyexp/tasks/__init__.py``.
"""

import math
from dataclasses import dataclass, field

import torch

# The runner's default objective specs (see toyexp/runner.py for the spec syntax).
STANDARD_OBJECTIVES = (
    "regression",
    "flow@9",
    "flow@1",
    "straight_flow",
    "residual_regression",
    "tsd",
    "mip",
    "mip@1",
    "mip_dagger",
    "mip_nosup",
)
# Free extra read-outs of nets trained anyway (flow from z = 0, as the authors' toy code
# evaluates it) and the authors' toy-code "straight flow", so the report's rows have a match.
REPORT_MATCHES = ("flow@9:zero", "straight_flow[toy_code]@9")


@dataclass(frozen=True)
class Config:
    """Data size and the training budget of one task configuration.

    ``hidden``/``depth`` size ``toyexp.gcp.nets.ConditionalMLP``; ``steps``, ``batch_size`` and
    ``lr`` go to ``toyexp.gcp.train.fit``; ``full_steps`` replaces ``steps`` under ``--full`` (which
    also sets hidden 256, depth 3). ``conds`` are the network conditionings run when the
    command line does not choose (``--cond``/``--full``). ``n_draws`` is the number of z draws
    of a ``:mean`` read-out. ``params`` holds the task's own data parameters.
    """

    n_train: int = 50
    n_eval: int = 2000
    hidden: int = 64
    depth: int = 3
    steps: int = 1000
    full_steps: int = 3000
    batch_size: int = 50
    lr: float = 1e-3
    conds: tuple[str, ...] = ("film",)
    n_draws: int = 32
    data_seed: int = 0
    params: dict = field(default_factory=dict)


@dataclass
class Data:
    """Training and evaluation tensors of a task, plus what its metrics need.

    ``train_obs (N, 1)``, ``train_act (N, *act_shape)``, ``eval_obs (M, 1)``,
    ``eval_act (M, *act_shape)``; ``info`` holds task-specific arrays (projectors, axes, ...).
    """

    train_obs: torch.Tensor
    train_act: torch.Tensor
    eval_obs: torch.Tensor
    eval_act: torch.Tensor
    info: dict = field(default_factory=dict)

    @property
    def act_shape(self) -> tuple[int, ...]:
        return tuple(self.train_act.shape[1:])


def l1_l2(pred: torch.Tensor, target: torch.Tensor) -> dict[str, float]:
    """``l1`` = mean |error| and ``l2`` = sqrt(mean error^2), both over every evaluation point
    and output coordinate (the authors' toy code's definitions, so the numbers compare)."""
    diff = (pred - target).double()
    return {"l1": diff.abs().mean().item(), "l2": diff.square().mean().sqrt().item()}


def trig_sum(
    c: torch.Tensor, freqs: torch.Tensor, phases: torch.Tensor, weights: torch.Tensor
) -> torch.Tensor:
    """sum_k w_k trig_k(omega_k c + phi_k), trig_k = sin for even k and cos for odd k.

    ``c (M,)``; ``freqs``, ``phases``, ``weights`` are ``(..., K)``; returns ``(M, ...)``.
    """
    angles = c.double().reshape(-1, *([1] * freqs.dim())) * freqs.double() + phases.double()
    is_cos = (torch.arange(freqs.shape[-1]) % 2 == 1).expand_as(angles)
    terms = torch.where(is_cos, angles.cos(), angles.sin()) * weights.double()
    return terms.sum(dim=-1).float()


def residual_ratio(vectors: torch.Tensor, projector: torch.Tensor) -> torch.Tensor:
    """||(I - P) v|| / ||v|| for each row ``v`` of ``vectors (M, d)``; ``projector`` is ``(d, d)``
    or ``(M, d, d)``. Rows with ||v|| = 0 give NaN (the ratio is undefined there)."""
    v = vectors.double()
    p = projector.double()
    projected = v @ p.T if p.dim() == 2 else torch.einsum("mij,mj->mi", p, v)
    norms = v.norm(dim=-1)
    ratio = (v - projected).norm(dim=-1) / norms
    return torch.where(norms > 1e-12, ratio, torch.full_like(ratio, math.nan))


def nanmean(x: torch.Tensor) -> float:
    """Mean over the non-NaN entries (NaN if there are none)."""
    return x.double().nanmean().item()


def grid(low: float, high: float, n: int) -> torch.Tensor:
    """``n`` evenly spaced points from ``low`` to ``high`` inclusive, shape ``(n, 1)``."""
    return torch.linspace(low, high, n).reshape(-1, 1)


def seeds_label(rows: list[dict]) -> str:
    """What the bars of ``rows`` show: ``"mean ± std over n seeds"``, or ``"one seed"``."""
    counts = {r.get("n", 2) for r in rows}
    if counts == {1}:
        return "one seed, no error bar"
    n = min(counts)
    return f"mean ± std over {n} seeds" if len(counts) == 1 else f"mean ± std over >= {n} seeds"


def bar_chart(ax, summary: list[dict], metric: str, log: bool = True) -> None:
    """Bars of ``metric`` (mean ± std over seeds, or one seed's value without an error bar)
    for every non-reference row of ``summary``."""
    rows = [r for r in summary if not r["objective"].startswith("ref:")]
    labels = [
        r["objective"] + ("" if r.get("cond") in (None, "film") else f" [{r['cond']}]")
        for r in rows
    ]
    ax.bar(
        range(len(rows)),
        [r[f"{metric}_mean"] for r in rows],
        yerr=[r[f"{metric}_std"] if r.get("n", 2) > 1 else 0.0 for r in rows],
        color="tab:blue",
    )
    if log:
        ax.set_yscale("log")
    ax.set_xticks(range(len(rows)), labels, rotation=60, ha="right", fontsize=7)
    ax.set_ylabel(metric)
    ax.set_title(f"{metric} ({seeds_label(rows)})")
