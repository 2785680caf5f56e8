"""The one training loop: every toy task, Push-T policy and notebook trains through ``fit``.

    config = OptimConfig(steps=2000, batch_size=256, lr=1e-3)
    history = fit("mip", net, (obs, act), config, seed=0)

Adam on the batch mean of ``objective.loss``, the per-sample losses ``(B,)``; minibatches are
drawn by shuffling the data once per epoch. This module says what is trained (the config, the
data, the losses, one network or a stack of seeds); the step loop they share (optimiser,
learning-rate schedule, EMA, clipping, callbacks) is ``toyexp.gcp.loop``. ``seed`` drives the
batch order and every noise draw of the objective (through one ``torch.Generator``), so the same
seed, data and initial network give the same loss history. Network initialisation is the
caller's (seed it with ``torch.manual_seed`` before building the network).

``OptimConfig`` holds every optimisation option, one field each, with its help, type and choices in
the field's metadata: the command lines build their flags from it
(``toyexp.plumbing.cli.add_dataclass_options``) and ``minipusht``'s ``TrainConfig`` extends it, so a
new option is one field here. Options for longer runs (all off by default): a learning-rate warm-up
and decay, decoupled weight decay (AdamW's), gradient-norm clipping, an exponential moving average
(EMA) of the weights with an optional warm-up, and a ``callback`` that sees the weights being
trained (the averaged ones under EMA) every ``callback_every`` steps, for learning curves.

``fit_seeds`` trains K networks of one shape, one per seed, as one batched model
(``toyexp.gcp.batched``). ``fit`` trains a network that stacks (``batched.can_stack``: the toy
``ConditionalMLP``) through the same batched path with K = 1, so that a network trained alone
and in a batch of seeds is bit for bit the same for the same seed on the same machine
(``tests/test_batched.py``); a network that does not stack (the U-Net, dropout) trains as is.
``python -m toyexp.bench --batching`` measures what batching buys.

Loss conventions: ``loss_reduction="sum"`` (the default) keeps each objective's loss as its file
defines it, the error summed over every action dimension, a chunk ``(H, A)`` counting ``H * A``
(``toyexp.gcp.objectives._common.error``), as in the paper's equations. ``"horizon_mean"`` is the
authors' public code's: summed over the last axis (the action's own dimensions) and averaged
over the others, i.e. the summed loss divided by ``H``; flat actions are unchanged.
``loss_scale`` multiplies the loss before the backward pass (their config's ``loss_scale``). Both
matter only where something in the update is not scale-free: with gradient clipping (the clip
acts on the scaled gradient) and, slightly, through Adam's ``eps``; Adam's step is otherwise
invariant to a constant factor on the loss. The history records the loss under the reduction,
before the scale.

``precision="bf16"`` runs each loss (forward, and so the backward) under bfloat16 autocast:
matmuls in bfloat16, weights, optimiser state and EMA in float32 (mixed precision), faster on
CPUs with bfloat16 dot-product instructions (``python -m minipusht.bench`` prints both rates);
the trained network is then used in float32.
"""

import math
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from types import ModuleType

import torch

from . import batched, loop, objectives

LR_SCHEDULES = ("constant", "cosine", "linear")
PRECISIONS = ("fp32", "bf16")
LOSS_REDUCTIONS = ("sum", "horizon_mean")  # ours (the paper's equations), the authors' code's
Data = tuple[torch.Tensor, torch.Tensor]  # (obs (N, obs_dim), act (N, *act_shape))


def option(help: str, *, type=None, choices: Sequence[str] | None = None, key: bool = True):
    """A dataclass field's metadata for the generated command-line flag: ``help``; ``type``
    (needed when the default is None; else the default's type); ``choices``; ``key=False`` for a
    field that does not change what is trained (left out of checkpoint cache keys)."""
    return {"help": help, "type": type, "choices": choices, "key": key}


@dataclass(frozen=True)
class OptimConfig:
    """Every option of the optimisation ``fit`` and ``fit_seeds`` run (see the module docstring).

    A field's default is what the option was before it existed, so that a new field changes no
    earlier run (and no checkpoint's cache key, ``minipusht.policies.training.cache_key``)."""

    steps: int = field(default=1000, metadata=option("gradient steps"))
    batch_size: int = field(default=256, metadata=option("minibatch size (capped at the data)"))
    lr: float = field(default=1e-3, metadata=option("Adam learning rate (the peak one)"))
    ema: float | None = field(
        default=None, metadata=option("weight EMA decay, e.g. 0.999 (None: no EMA)", type=float)
    )
    ema_warmup: bool = field(
        default=False, metadata=option("ramp the EMA decay up as (1 + n) / (10 + n)")
    )
    weight_decay: float = field(
        default=0.0, metadata=option("decoupled weight decay (AdamW); 0: plain Adam")
    )
    lr_schedule: str = field(
        default="constant", metadata=option("learning-rate decay", choices=LR_SCHEDULES)
    )
    warmup: float = field(
        default=0.0, metadata=option("fraction of the steps spent warming the learning rate up")
    )
    lr_final: float = field(
        default=0.0, metadata=option("decayed learning rate at the end, as a fraction of lr")
    )
    grad_clip: float | None = field(
        default=None, metadata=option("clip the gradient's global norm to this", type=float)
    )
    precision: str = field(
        default="fp32",
        metadata=option("training arithmetic (bf16: bfloat16 autocast)", choices=PRECISIONS),
    )
    loss_reduction: str = field(
        default="sum",
        metadata=option(
            "sum: the error summed over the chunk (the paper's equations); horizon_mean: "
            "averaged over its horizon (the authors' code)",
            choices=LOSS_REDUCTIONS,
        ),
    )
    loss_scale: float = field(
        default=1.0, metadata=option("factor on the loss before the backward pass and any clip")
    )
    device: str = field(
        default="cpu",
        metadata=option("where the network trains: cpu, or cuda where available", key=False),
    )

    def __post_init__(self) -> None:
        if self.steps < 1 or self.batch_size < 1:
            raise ValueError(f"steps and batch_size must be positive, got {self.steps}, "
                             f"{self.batch_size}")  # fmt: skip
        for name, valid in (("lr_schedule", LR_SCHEDULES), ("precision", PRECISIONS),
                            ("loss_reduction", LOSS_REDUCTIONS)):  # fmt: skip
            if getattr(self, name) not in valid:
                raise ValueError(f"unknown {name} {getattr(self, name)!r}; valid: "
                                 f"{', '.join(valid)}")  # fmt: skip
        if not 0.0 <= self.warmup < 1.0:
            raise ValueError(f"warmup is a fraction of the steps in [0, 1), got {self.warmup}")
        if not (math.isfinite(self.loss_scale) and self.loss_scale > 0):
            raise ValueError(f"loss_scale must be a positive number, got {self.loss_scale}")

    @classmethod
    def of(cls, config) -> "OptimConfig":
        """The ``OptimConfig`` part of ``config`` (an instance of a dataclass extending it)."""
        return cls(**{name: getattr(config, name) for name in cls.__dataclass_fields__})


def training_device(device: str) -> torch.device:
    """``torch.device(device)``; ``ValueError`` naming the devices this machine has when it is
    not available here."""
    available = ["cpu"] + (["cuda"] if torch.cuda.is_available() else [])
    mps = getattr(torch.backends, "mps", None)
    available += ["mps"] if mps is not None and mps.is_available() else []
    if device.split(":")[0] not in available:
        raise ValueError(f"device {device!r} is not available here; valid: {', '.join(available)}")
    return torch.device(device)


def reduction_divisor(act: torch.Tensor, loss_reduction: str) -> int:
    """What the summed loss is divided by under ``loss_reduction``: 1 for ``"sum"``; for
    ``"horizon_mean"`` the product of ``act``'s dimensions between the batch and the last one
    (a chunk ``(B, H, A)``: ``H``; flat ``(B, A)``: 1)."""
    if loss_reduction not in LOSS_REDUCTIONS:
        raise ValueError(
            f"unknown loss_reduction {loss_reduction!r}; valid: {', '.join(LOSS_REDUCTIONS)}"
        )
    return math.prod(act.shape[1:-1]) if loss_reduction == "horizon_mean" else 1


def fit(
    objective: str | ModuleType,
    net: torch.nn.Module,
    data: Data,
    config: OptimConfig,
    *,
    seed: int,
    callback: Callable[[int, torch.nn.Module], None] | None = None,
    callback_every: int = 0,
    progress: bool = True,
    **hparams,
) -> list[float]:
    """Train ``net`` in place on ``data = (obs (N, obs_dim), act (N, *act_shape))``.

    Args:
        objective: an objective module or its registry name (see ``toyexp.gcp.objectives``).
        config: the optimisation (steps, batch size, learning rate, ...; ``OptimConfig``).
        seed: seeds the batch order and all noise draws.
        callback: ``callback(step, net)`` after ``step`` steps (every ``callback_every``, and
            after the last), with the averaged weights under EMA; it must not change them.
        progress: show a tqdm bar with the running loss.
        **hparams: passed to ``objective.loss`` (``norm``, ``t_star``, ``variant``, a frozen
            ``teacher`` network, ...).

    Returns:
        The training loss at every step (``config.steps`` floats).
    """
    module = objectives.get(objective)
    on = training_device(config.device)
    data = (data[0].to(on), data[1].to(on))
    hparams = {k: v.to(on) if isinstance(v, torch.nn.Module) else v for k, v in hparams.items()}
    networks = [net.to(on), *(v for v in hparams.values() if isinstance(v, torch.nn.Module))]
    if all(batched.can_stack(n) for n in networks):  # the path fit_seeds takes: bit-identical
        hparams = {k: [v] if isinstance(v, torch.nn.Module) else v for k, v in hparams.items()}
        return _fit_stacked(module, [net], [data], config, [seed], progress, callback,
                            callback_every, hparams)[0]  # fmt: skip
    obs, act = data
    _check(obs, act)
    generator = torch.Generator(device=obs.device).manual_seed(seed)
    batches = loop.Batches(obs.shape[0], config.batch_size, generator, obs.device)
    divisor = reduction_divisor(act, config.loss_reduction)

    def batch():
        idx = batches.next()
        return obs[idx], act[idx]

    def losses(obs_b, act_b):
        out = _per_sample(module, module.loss(net, obs_b, act_b, generator=generator, **hparams),
                          obs_b.shape[0])  # fmt: skip
        return (out.mean() / divisor)[None]

    def clip(max_norm):
        torch.nn.utils.clip_grad_norm_(net.parameters(), max_norm)

    def snapshot(model):
        return model

    (history,) = loop.run(module.NAME, net, batch, losses, clip, config, snapshot, callback,
                          callback_every, progress)  # fmt: skip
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
        module.loss(net, obs, act, generator=generator, **hparams).mean().backward()
    return int(counter.get_total_flops())


def fit_seeds(
    objective: str | ModuleType,
    nets: list[torch.nn.Module],
    data: list[Data],
    config: OptimConfig,
    *,
    seeds: list[int],
    progress: bool = True,
    **hparams,
) -> list[list[float]]:
    """``fit`` of ``nets[k]`` on ``data[k] = (obs, act)`` from ``seeds[k]``, for every k at once.

    The K networks share one architecture that stacks (``batched.can_stack``; each initialised
    by the caller, as for ``fit``) and are trained as one batched model (``toyexp.gcp.batched``):
    every draw of seed k from its own generator, its loss the mean of its own rows' per-sample
    losses, so each network ends bit for bit where ``fit`` takes it. A hyper-parameter given as
    a list of K networks (``teacher=[...]``, one per seed) is stacked likewise. The datasets may
    differ per seed but must have the same shapes. Returns the K loss histories.
    """
    module = objectives.get(objective)
    if not (len(data) == len(seeds) == len(nets)) or not nets:
        raise ValueError(f"need one (obs, act) and seed per network, got {len(data)}, "
                         f"{len(seeds)} for {len(nets)} networks")  # fmt: skip
    on = training_device(config.device)
    data = [(o.to(on), a.to(on)) for o, a in data]
    nets = [net.to(on) for net in nets]
    hparams = {k: [n.to(on) for n in v] if _networks(v) else v for k, v in hparams.items()}
    return _fit_stacked(module, nets, data, config, seeds, progress, None, 0, hparams)


def _fit_stacked(module, nets, data, config, seeds, progress, callback, callback_every, hparams):
    """``fit_seeds``, with ``fit``'s ``callback`` (called with ``nets[0]``) when K = 1."""
    k = len(nets)
    for o, a in data:
        _check(o, a)
    if len({tuple(o.shape) for o, _ in data}) > 1 or len({tuple(a.shape) for _, a in data}) > 1:
        raise ValueError("fit_seeds needs every seed's data of the same shape")
    obs, act = [o for o, _ in data], [a for _, a in data]
    device = obs[0].device
    divisor = reduction_divisor(act[0], config.loss_reduction)
    generators = [torch.Generator(device=device).manual_seed(s) for s in seeds]
    placeholder = torch.Generator(device=device)
    b = min(config.batch_size, obs[0].shape[0])
    batches = [loop.Batches(obs[0].shape[0], config.batch_size, g, device) for g in generators]
    model = batched.stack_networks(nets)
    hparams = {name: batched.stack_networks(list(v)).requires_grad_(False) if _networks(v) else v
               for name, v in hparams.items()}  # fmt: skip

    def batch():
        idx = [q.next() for q in batches]
        return (torch.cat([o[i] for o, i in zip(obs, idx, strict=True)]),
                torch.cat([a[i] for a, i in zip(act, idx, strict=True)]))  # fmt: skip

    def losses(obs_b, act_b):
        with batched.SeedDraws(placeholder, generators, b):
            out = module.loss(model, obs_b, act_b, generator=placeholder, **hparams)
        return _per_sample(module, out, k * b).view(k, b).mean(dim=1) / divisor

    def clip(max_norm):
        batched.clip_per_seed(list(model.parameters()), max_norm)

    def snapshot(stacked):
        batched.unstack_into(stacked, nets)
        return nets[0].eval()

    histories = loop.run(module.NAME, model, batch, losses, clip, config, snapshot, callback,
                         callback_every, progress)  # fmt: skip
    batched.unstack_into(model, nets)
    for net in nets:
        net.eval()
    return histories


def _networks(value) -> bool:
    """Whether the hyper-parameter ``value`` is a list of networks, one per seed."""
    return isinstance(value, (list, tuple)) and all(isinstance(v, torch.nn.Module) for v in value)


def _per_sample(module, out: torch.Tensor, rows: int) -> torch.Tensor:
    """``out`` after ``ValueError`` unless it is the per-sample losses ``(rows,)``."""
    if tuple(out.shape) != (rows,):
        raise ValueError(f"{module.NAME}: loss must return the per-sample losses, shape "
                         f"({rows},), got {tuple(out.shape)}")  # fmt: skip
    return out


def _check(obs, act) -> None:
    """``ValueError`` naming what is wrong with ``fit``'s data."""
    if obs.shape[0] != act.shape[0] or obs.dim() != 2:
        raise ValueError(
            f"need obs (N, obs_dim) and act (N, ...) with equal N, "
            f"got {tuple(obs.shape)} and {tuple(act.shape)}"
        )
