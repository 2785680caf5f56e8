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

``fit_seeds`` trains K networks of one shape, one per seed, as one batched model
(``toyexp.batched``): each ends where its own ``fit`` would, up to float rounding.
``python -m toyexp.bench --batching`` measures what that, and Adam's ``fused`` update, buy.

Loss conventions: ``loss_reduction="sum"`` (the default) keeps each objective's loss as its file
defines it, the error summed over every action dimension, a chunk ``(H, A)`` counting ``H * A``
(``toyexp.objectives._common.error``), as in the paper's equations. ``"horizon_mean"`` is the
authors' public code's: summed over the last axis (the action's own dimensions) and averaged
over the others, i.e. the summed loss divided by ``H``; flat actions are unchanged.
``loss_scale`` multiplies the loss before the backward pass (their config's ``loss_scale``). Both
matter only where something in the update is not scale-free: with gradient clipping (the clip
acts on the scaled gradient) and, slightly, through Adam's ``eps``; Adam's step is otherwise
invariant to a constant factor on the loss. The history records the loss under the reduction,
before the scale.

``precision="bf16"`` runs each loss (forward, and so the backward) under bfloat16 autocast:
matmuls in bfloat16, weights, optimiser state and EMA in float32 (mixed precision). On CPUs with
bfloat16 dot-product instructions (AVX-512 BF16) a step of a 256-wide MLP is faster; the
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
# Where the training commands train when not told: ``$TRAINING_DEVICE`` (set by their
# ``--device``, and so inherited by the worker processes they start), else the CPU.
DEVICE_VARIABLE = "TRAINING_DEVICE"


def training_device(device: str | None = None) -> torch.device:
    """``device``, else ``$TRAINING_DEVICE``, else cpu; ``ValueError`` naming the devices this
    machine has when the one asked for is not available."""
    import os

    name = device or os.environ.get(DEVICE_VARIABLE) or "cpu"
    available = ["cpu"] + (["cuda"] if torch.cuda.is_available() else [])
    mps = getattr(torch.backends, "mps", None)
    available += ["mps"] if mps is not None and mps.is_available() else []
    if name.split(":")[0] not in available:
        raise ValueError(f"device {name!r} is not available here; valid: {', '.join(available)}")
    return torch.device(name)


PRECISIONS = ("fp32", "bf16")
LOSS_REDUCTIONS = ("sum", "horizon_mean")  # ours (the paper's equations), the authors' code's


def reduction_divisor(act: torch.Tensor, loss_reduction: str) -> int:
    """What the summed loss is divided by under ``loss_reduction``: 1 for ``"sum"``; for
    ``"horizon_mean"`` the product of ``act``'s dimensions between the batch and the last one
    (a chunk ``(B, H, A)``: ``H``; flat ``(B, A)``: 1)."""
    if loss_reduction not in LOSS_REDUCTIONS:
        raise ValueError(
            f"unknown loss_reduction {loss_reduction!r}; valid: {', '.join(LOSS_REDUCTIONS)}"
        )
    return math.prod(act.shape[1:-1]) if loss_reduction == "horizon_mean" else 1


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
    loss_reduction: str = "sum",
    loss_scale: float = 1.0,
    fused: bool = False,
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
        loss_reduction: ``"sum"`` (the objective's loss as defined) or ``"horizon_mean"`` (the
            authors' code's: divided by the chunk length ``H``; see above).
        loss_scale: factor on the loss before the backward pass (1: none; see above).
        fused: Adam's fused update (one kernel per parameter) instead of the multi-tensor
            ``foreach`` one: faster for small networks (toyexp.bench --batching), the same update up
            to float rounding (so not bitwise the weights of a ``foreach`` run).
        callback: ``callback(step, model)`` after ``step`` steps (every ``callback_every``, and
            after the last), with the averaged weights under EMA; it must not change them.
        progress: show a tqdm bar with the running loss.
        **hparams: passed to ``objective.loss`` (``norm``, ``t_star``, ``variant``, ...).

    Returns:
        The training loss at every step (``steps`` floats).
    """
    module = objectives.get(objective)
    _check(obs, act, steps, batch_size, lr_schedule, warmup, precision)
    generator = torch.Generator(device=obs.device).manual_seed(seed)
    batches = _Batches(obs.shape[0], batch_size, generator, obs.device)

    def batch():
        idx = batches.next()
        return obs[idx], act[idx]

    divisor = reduction_divisor(act, loss_reduction)

    def losses(obs_b, act_b):
        out = module.loss(net, obs_b, act_b, generator=generator, **hparams)[None]
        return out if divisor == 1 else out / divisor

    def clip(max_norm):
        torch.nn.utils.clip_grad_norm_(net.parameters(), max_norm)

    (history,) = _loop(
        module, net, batch, losses, clip, steps=steps, lr=lr, ema=ema, ema_warmup=ema_warmup,
        weight_decay=weight_decay, lr_schedule=lr_schedule, warmup=warmup, lr_final=lr_final,
        grad_clip=grad_clip, precision=precision, device=obs.device, fused=fused, callback=callback,
        callback_every=callback_every, progress=progress, loss_scale=loss_scale,
    )  # fmt: skip
    return history


def flop_per_step(
    objective: str | ModuleType,
    net: torch.nn.Module,
    obs: torch.Tensor,
    act: torch.Tensor,
    **hparams,
) -> int:
    """FLOP of one training step of ``net`` on the batch ``(obs, act)``: ``objective.loss``
    (with ``hparams``, e.g. a distilled objective's ``teacher``, whose forward passes count) and
    its backward, counted by ``torch.utils.flop_counter`` (matmuls and convolutions; the
    optimiser's and the elementwise work are left out). Noise is drawn from a fixed seed."""
    from torch.utils.flop_counter import FlopCounterMode

    module = objectives.get(objective)
    generator = torch.Generator(device=obs.device).manual_seed(0)
    with FlopCounterMode(display=False) as counter:
        module.loss(net, obs, act, generator=generator, **hparams).backward()
    return int(counter.get_total_flops())


def fit_seeds(
    objective: str | ModuleType,
    nets: list[torch.nn.Module],
    obs: list[torch.Tensor],
    act: list[torch.Tensor],
    *,
    seeds: list[int],
    steps: int,
    batch_size: int,
    lr: float,
    ema: float | None = None,
    ema_warmup: bool = False,
    weight_decay: float = 0.0,
    lr_schedule: str = "constant",
    warmup: float = 0.0,
    lr_final: float = 0.0,
    grad_clip: float | None = None,
    precision: str = "fp32",
    loss_reduction: str = "sum",
    loss_scale: float = 1.0,
    fused: bool = False,
    progress: bool = True,
    **hparams,
) -> list[list[float]]:
    """``fit`` of ``nets[k]`` on ``(obs[k], act[k])`` from ``seeds[k]``, for every k at once.

    The K networks share one architecture (each initialised by the caller, as for ``fit``) and
    are trained as one batched model (``toyexp.batched``): same options as ``fit`` (no
    ``callback``), every draw of seed k from its own generator, so each network ends where
    ``fit`` would have taken it, up to float rounding. A hyper-parameter given as a list of K
    networks (``teacher=[...]``, one per seed) is stacked likewise. The datasets may differ per
    seed but must have the same number of rows and shapes. Returns the K loss histories.
    """
    from . import batched

    module = objectives.get(objective)
    k = len(nets)
    if not (len(obs) == len(act) == len(seeds) == k) or k == 0:
        raise ValueError(f"need one obs, act and seed per network, got {len(obs)}, {len(act)}, "
                         f"{len(seeds)} for {k} networks")  # fmt: skip
    for o, a in zip(obs, act, strict=True):
        _check(o, a, steps, batch_size, lr_schedule, warmup, precision)
    if len({tuple(o.shape) for o in obs}) > 1 or len({tuple(a.shape) for a in act}) > 1:
        raise ValueError("fit_seeds needs every seed's data of the same shape")
    device = obs[0].device
    divisor = reduction_divisor(act[0], loss_reduction)
    generators = [torch.Generator(device=device).manual_seed(s) for s in seeds]
    placeholder = torch.Generator(device=device)
    b = min(batch_size, obs[0].shape[0])
    batches = [_Batches(obs[0].shape[0], batch_size, g, device) for g in generators]
    model = batched.stack_networks(nets)
    hparams = {name: batched.stack_networks(list(v)).requires_grad_(False)
               if isinstance(v, (list, tuple)) and v and isinstance(v[0], torch.nn.Module) else v
               for name, v in hparams.items()}  # fmt: skip

    def batch():
        idx = [q.next() for q in batches]
        return (torch.cat([o[i] for o, i in zip(obs, idx, strict=True)]),
                torch.cat([a[i] for a, i in zip(act, idx, strict=True)]))  # fmt: skip

    def losses(obs_b, act_b):
        with batched.SeedDraws(placeholder, generators, b):
            out = module.loss(model, obs_b, act_b, generator=placeholder, **hparams)
        if out.shape != (k,):
            raise ValueError(f"{module.NAME}: its loss does not reduce through _common.error, "
                             "so fit_seeds cannot split it by seed")  # fmt: skip
        return out if divisor == 1 else out / divisor

    def clip(max_norm):
        batched.clip_per_seed(list(model.parameters()), max_norm)

    with batched.split_by_seed(module, k):  # every loss of the loop reduces per seed
        histories = _loop(
            module, model, batch, losses, clip, steps=steps, lr=lr, ema=ema,
            ema_warmup=ema_warmup, weight_decay=weight_decay, lr_schedule=lr_schedule,
            warmup=warmup, lr_final=lr_final, grad_clip=grad_clip, precision=precision,
            device=device, fused=fused, progress=progress, loss_scale=loss_scale,
        )  # fmt: skip
    batched.unstack_into(model, nets)
    for net in nets:
        net.eval()
    return histories


def _check(obs, act, steps, batch_size, lr_schedule, warmup, precision) -> None:
    """``ValueError`` naming what is wrong with ``fit``'s arguments."""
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


class _Batches:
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


def _loop(
    module, model, batch, losses, clip, *, steps, lr, ema, ema_warmup, weight_decay,
    lr_schedule, warmup, lr_final, grad_clip, precision, device, fused=False, callback=None,
    callback_every=0, progress=True, loss_scale=1.0,
) -> list[list[float]]:  # fmt: skip
    """The loop ``fit`` and ``fit_seeds`` share: ``batch()`` -> minibatch, ``losses(obs, act)``
    -> the per-seed losses ``(K,)`` (their sum, times ``loss_scale``, is minimised),
    ``clip(max_norm)``; returns the
    K loss histories and leaves the (averaged, under EMA) weights in ``model``."""
    if not (math.isfinite(loss_scale) and loss_scale > 0):
        raise ValueError(f"loss_scale must be a positive number, got {loss_scale}")
    autocast = torch.autocast(device.type, torch.bfloat16, enabled=precision == "bf16")
    # foreach: one kernel per operation over all parameters, bitwise equal to the per-tensor
    # loop (PyTorch's default off GPU), a few times faster for many small tensors; fused: one
    # kernel per parameter for the whole update, faster still (see ``fit``'s ``fused``).
    impl = {"fused": True} if fused else {"foreach": True}
    if weight_decay:
        optimizer = torch.optim.AdamW(model.parameters(), lr=lr, weight_decay=weight_decay, **impl)
    else:
        optimizer = torch.optim.Adam(model.parameters(), lr=lr, **impl)
    schedule = None
    if lr_schedule != "constant" or warmup > 0:
        schedule = torch.optim.lr_scheduler.LambdaLR(
            optimizer, lambda s: lr_factor(s, steps, lr_schedule, warmup, lr_final)
        )
    averaged = copy.deepcopy(model).requires_grad_(False) if ema is not None else None
    if averaged is not None:
        avg_params, params = list(averaged.parameters()), list(model.parameters())
    histories: list[list[float]] = []
    model.train()
    bar = tqdm(range(steps), desc=f"fit {module.NAME}", disable=not progress, leave=False)
    for step in bar:
        obs_b, act_b = batch()
        with autocast:
            loss = losses(obs_b, act_b)
        optimizer.zero_grad(set_to_none=True)
        (loss.sum() if loss_scale == 1.0 else loss.sum() * loss_scale).backward()
        if grad_clip is not None:
            clip(grad_clip)
        optimizer.step()
        if schedule is not None:
            schedule.step()
        if averaged is not None:
            decay = ema_decay(step, ema, ema_warmup)
            with torch.no_grad():
                torch._foreach_lerp_(avg_params, params, 1 - decay)  # avg += (1-decay)(p-avg)
        histories.append(loss.tolist())
        if progress and (step % 50 == 0 or step == steps - 1):
            recent = [sum(h) / len(h) for h in histories[-50:]]
            bar.set_postfix(loss=f"{sum(recent) / len(recent):.4f}")
        if callback is not None and (
            step == steps - 1 or (callback_every and (step + 1) % callback_every == 0)
        ):
            snapshot = averaged if averaged is not None else model
            snapshot.eval()
            callback(step + 1, snapshot)
            model.train()
    if averaged is not None:
        model.load_state_dict(averaged.state_dict())
    model.eval()
    return [list(seed) for seed in zip(*histories, strict=True)]
