"""The optimisation loop ``fit`` and ``fit_seeds`` share (``toyexp.gcp.train``): the step
sequence of every training run in the project.

    histories = loop.run("mip", model, batch, losses, clip, config, snapshot, None, 0, True)

``train`` says what is trained: it hands ``run`` the model (one network, or K seeds stacked by
``batched``) and closures that draw a minibatch (``Batches``, each seed's data shuffled once per
epoch by its own generator), compute the per-seed losses and clip the gradient. ``run`` owns how
the steps go: the optimiser (Adam, or AdamW under weight decay), the learning-rate warm-up and
decay (``lr_factor``), bfloat16 autocast, the loss scale, the weight EMA (``ema_decay``) and the
learning-curve callback, each read from an ``OptimConfig``. It knows no objective and no stacking:
a new optimisation option is a field of ``OptimConfig`` that ``run`` reads.
"""

from __future__ import annotations

import copy
import math
from collections.abc import Callable
from typing import TYPE_CHECKING

import torch
from tqdm.auto import tqdm

if TYPE_CHECKING:
    from .train import OptimConfig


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


class Batches:
    """Minibatch indices of one seed: the data shuffled once per epoch by its generator."""

    def __init__(self, n: int, batch_size: int, generator: torch.Generator, device) -> None:
        self.n, self.size = n, min(batch_size, n)
        self.generator, self.device = generator, device
        self.order, self.cursor = torch.randperm(n, generator=generator, device=device), 0

    def next(self) -> torch.Tensor:
        if self.cursor + self.size > self.n:
            self.order = torch.randperm(self.n, generator=self.generator, device=self.device)
            self.cursor = 0
        idx = self.order[self.cursor : self.cursor + self.size]
        self.cursor += self.size
        return idx


def run(
    name: str, model: torch.nn.Module, batch: Callable[[], tuple[torch.Tensor, torch.Tensor]],
    losses: Callable[[torch.Tensor, torch.Tensor], torch.Tensor], clip: Callable[[float], None],
    config: OptimConfig, snapshot: Callable[[torch.nn.Module], torch.nn.Module],
    callback: Callable[[int, torch.nn.Module], None] | None, callback_every: int, progress: bool,
) -> list[list[float]]:  # fmt: skip
    """The loop ``fit`` and ``fit_seeds`` share (``name``: the objective's, for the progress
    bar): ``batch()`` -> minibatch, ``losses(obs, act)``
    -> the per-seed losses ``(K,)`` (their sum, times ``loss_scale``, is minimised),
    ``clip(max_norm)``, ``snapshot(model)`` -> the network ``callback`` sees; returns the K loss
    histories and leaves the (averaged, under EMA) weights in ``model``."""
    c = config
    device = next(model.parameters()).device
    autocast = torch.autocast(device.type, torch.bfloat16, enabled=c.precision == "bf16")
    # foreach: one kernel per operation over all parameters, elementwise, so a seed's update
    # does not depend on how many seeds share the stacked tensors (tests/test_batched.py).
    impl = {"foreach": True}
    if c.weight_decay:
        optimizer = torch.optim.AdamW(model.parameters(), lr=c.lr, weight_decay=c.weight_decay,
                                      **impl)  # fmt: skip
    else:
        optimizer = torch.optim.Adam(model.parameters(), lr=c.lr, **impl)
    schedule = None
    if c.lr_schedule != "constant" or c.warmup > 0:
        schedule = torch.optim.lr_scheduler.LambdaLR(
            optimizer, lambda s: lr_factor(s, c.steps, c.lr_schedule, c.warmup, c.lr_final)
        )
    averaged = copy.deepcopy(model).requires_grad_(False) if c.ema is not None else None
    if averaged is not None:
        avg_params, params = list(averaged.parameters()), list(model.parameters())
    histories: list[list[float]] = []
    model.train()
    bar = tqdm(range(c.steps), desc=f"fit {name}", disable=not progress, leave=False)
    for step in bar:
        obs_b, act_b = batch()
        with autocast:
            loss = losses(obs_b, act_b)
        optimizer.zero_grad(set_to_none=True)
        (loss.sum() if c.loss_scale == 1.0 else loss.sum() * c.loss_scale).backward()
        if c.grad_clip is not None:
            clip(c.grad_clip)
        optimizer.step()
        if schedule is not None:
            schedule.step()
        if averaged is not None:
            decay = ema_decay(step, c.ema, c.ema_warmup)
            with torch.no_grad():
                torch._foreach_lerp_(avg_params, params, 1 - decay)  # avg += (1-decay)(p-avg)
        histories.append(loss.tolist())
        if progress and (step % 50 == 0 or step == c.steps - 1):
            recent = [sum(h) / len(h) for h in histories[-50:]]
            bar.set_postfix(loss=f"{sum(recent) / len(recent):.4f}")
        if callback is not None and (
            step == c.steps - 1 or (callback_every and (step + 1) % callback_every == 0)
        ):
            current = averaged if averaged is not None else model
            current.eval()
            callback(step + 1, snapshot(current))
            model.train()
    if averaged is not None:
        model.load_state_dict(averaged.state_dict())
    model.eval()
    return [list(seed) for seed in zip(*histories, strict=True)]
