"""The one training loop: every toy task, Push-T policy and notebook trains through ``fit``.

    history = fit("mip", net, obs, act, steps=2000, batch_size=256, lr=1e-3, seed=0)

Adam on ``objective.loss``; minibatches are drawn by shuffling the data once per epoch. ``seed``
drives the batch order and every noise draw of the objective (through one ``torch.Generator``),
so the same seed, data and initial network give the same loss history. Network initialisation is
the caller's (seed it with ``torch.manual_seed`` before building the network).

Options for longer runs (all off by default): a learning-rate warm-up and decay, decoupled
weight decay (AdamW's), gradient-norm clipping, an exponential moving average (EMA) of the
weights with an optional warm-up, and a ``callback`` that sees the weights being trained (the
averaged ones under EMA) every ``callback_every`` steps, for learning curves.

``precision="bf16"`` runs each loss (forward, and so the backward) under bfloat16 autocast:
matmuls in bfloat16, weights, optimiser state and EMA in float32 (mixed precision). On CPUs with
bfloat16 dot-product instructions (AVX-512 BF16) a step of a 256-wide MLP is ~2.5x faster; the
trained network is then used in float32. ``python -m minipusht.bench`` prints both rates.
"""

import copy
import math
from collections.abc import Callable
from types import ModuleType

import torch
from tqdm.auto import tqdm

from . import objectives

LR_SCHEDULES = ("constant", "cosine", "linear")
PRECISIONS = ("fp32", "bf16")


def lr_factor(step: int, steps: int, schedule: str, warmup: float, final: float) -> float:
    """Multiplier of the peak learning rate at ``step`` (0-based) of ``steps``.

    A linear warm-up from ~0 over the first ``warmup`` fraction of the steps, then ``schedule``:
    ``"constant"`` stays at 1, ``"cosine"`` and ``"linear"`` decay towards ``final``, reached
    after the last step (without warm-up and with ``final = 0`` the cosine is PyTorch's
    ``CosineAnnealingLR(T_max=steps)``).
    """
    n_warm = int(round(warmup * steps))
    if step < n_warm:
        return (step + 1) / n_warm
    if schedule == "constant":
        return 1.0
    progress = (step - n_warm) / max(steps - n_warm, 1)
    shape = 0.5 * (1 + math.cos(math.pi * progress)) if schedule == "cosine" else 1 - progress
    return final + (1 - final) * shape


def ema_decay(step: int, ema: float, warmup: bool) -> float:
    """The EMA decay at ``step`` (0-based): ``ema``, or with warm-up
    ``min(ema, (1 + n) / (10 + n))`` at the n-th update, so that early averages do not remember
    the random initialisation."""
    return min(ema, (1 + step) / (10 + step)) if warmup else ema


def fit(
    objective: str | ModuleType,
    net: torch.nn.Module,
    obs: torch.Tensor,
    act: torch.Tensor,
    *,
    steps: int,
    batch_size: int,
    lr: float,
    seed: int,
    ema: float | None = None,
    ema_warmup: bool = False,
    weight_decay: float = 0.0,
    lr_schedule: str = "constant",
    warmup: float = 0.0,
    lr_final: float = 0.0,
    grad_clip: float | None = None,
    precision: str = "fp32",
    callback: Callable[[int, torch.nn.Module], None] | None = None,
    callback_every: int = 0,
    progress: bool = True,
    **hparams,
) -> list[float]:
    """Train ``net`` in place on ``(obs (N, obs_dim), act (N, *act_shape))``.

    Args:
        objective: an objective module or its registry name (see ``toyexp.objectives``).
        steps: number of gradient steps.
        batch_size: minibatch size (capped at N).
        lr: Adam learning rate (the peak one under a schedule).
        seed: seeds the batch order and all noise draws.
        ema: decay of an exponential moving average of the weights (e.g. 0.999); when set,
            the averaged weights are copied into ``net`` at the end.
        ema_warmup: ramp the decay up as ``(1 + n) / (10 + n)`` (see ``ema_decay``).
        weight_decay: decoupled weight decay (AdamW); 0 by default (plain Adam).
        lr_schedule: ``"constant"``, ``"cosine"`` or ``"linear"`` decay (see ``lr_factor``).
        warmup: fraction of the steps spent warming the rate up linearly (0: none).
        lr_final: the decayed rate at the last step, as a fraction of ``lr``.
        grad_clip: clip the gradient's global norm to this (None: no clipping).
        precision: ``"fp32"``, or ``"bf16"`` for bfloat16 autocast of the loss (see above).
        callback: ``callback(step, model)`` after ``step`` steps (every ``callback_every``, and
            after the last), with the averaged weights under EMA; it must not change them.
        progress: show a tqdm bar with the running loss.
        **hparams: passed to ``objective.loss`` (``norm``, ``t_star``, ``variant``, ...).

    Returns:
        The training loss at every step (``steps`` floats).
    """
    module = objectives.get(objective)
    if obs.shape[0] != act.shape[0] or obs.dim() != 2:
        raise ValueError(
            f"need obs (N, obs_dim) and act (N, ...) with equal N, "
            f"got {tuple(obs.shape)} and {tuple(act.shape)}"
        )
    if steps < 1 or batch_size < 1:
        raise ValueError(f"steps and batch_size must be positive, got {steps}, {batch_size}")
    if lr_schedule not in LR_SCHEDULES:
        raise ValueError(f"unknown lr_schedule {lr_schedule!r}; valid: {', '.join(LR_SCHEDULES)}")
    if not 0.0 <= warmup < 1.0:
        raise ValueError(f"warmup is a fraction of the steps in [0, 1), got {warmup}")
    if precision not in PRECISIONS:
        raise ValueError(f"unknown precision {precision!r}; valid: {', '.join(PRECISIONS)}")
    autocast = torch.autocast(obs.device.type, torch.bfloat16, enabled=precision == "bf16")
    generator = torch.Generator(device=obs.device).manual_seed(seed)
    # foreach: one kernel per operation over all parameters, bitwise equal to the per-tensor
    # loop (PyTorch's default off GPU), a few times faster for many small tensors.
    if weight_decay:
        optimizer = torch.optim.AdamW(
            net.parameters(), lr=lr, weight_decay=weight_decay, foreach=True
        )
    else:
        optimizer = torch.optim.Adam(net.parameters(), lr=lr, foreach=True)
    schedule = None
    if lr_schedule != "constant" or warmup > 0:
        schedule = torch.optim.lr_scheduler.LambdaLR(
            optimizer, lambda s: lr_factor(s, steps, lr_schedule, warmup, lr_final)
        )
    averaged = copy.deepcopy(net).requires_grad_(False) if ema is not None else None
    if averaged is not None:
        avg_params, params = list(averaged.parameters()), list(net.parameters())
    n, batch_size = obs.shape[0], min(batch_size, obs.shape[0])
    order, cursor = torch.randperm(n, generator=generator, device=obs.device), 0
    history: list[float] = []
    net.train()
    bar = tqdm(range(steps), desc=f"fit {module.NAME}", disable=not progress, leave=False)
    for step in bar:
        if cursor + batch_size > n:
            order, cursor = torch.randperm(n, generator=generator, device=obs.device), 0
        idx = order[cursor : cursor + batch_size]
        cursor += batch_size
        with autocast:
            loss = module.loss(net, obs[idx], act[idx], generator=generator, **hparams)
        optimizer.zero_grad(set_to_none=True)
        loss.backward()
        if grad_clip is not None:
            torch.nn.utils.clip_grad_norm_(net.parameters(), grad_clip)
        optimizer.step()
        if schedule is not None:
            schedule.step()
        if averaged is not None:
            decay = ema_decay(step, ema, ema_warmup)
            with torch.no_grad():
                torch._foreach_lerp_(avg_params, params, 1 - decay)  # avg += (1-decay)(p-avg)
        history.append(loss.item())
        if progress and (step % 50 == 0 or step == steps - 1):
            bar.set_postfix(loss=f"{sum(history[-50:]) / len(history[-50:]):.4f}")
        if callback is not None and (
            step == steps - 1 or (callback_every and (step + 1) % callback_every == 0)
        ):
            model = averaged if averaged is not None else net
            model.eval()
            callback(step + 1, model)
            net.train()
    if averaged is not None:
        net.load_state_dict(averaged.state_dict())
    net.eval()
    return history
