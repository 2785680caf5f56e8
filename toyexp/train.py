"""The one training loop: every toy task, Push-T policy and notebook trains through ``fit``.

    history = fit("mip", net, obs, act, steps=2000, batch_size=256, lr=1e-3, seed=0)

Adam on ``objective.loss``; minibatches are drawn by shuffling the data once per epoch. ``seed``
drives the batch order and every noise draw of the objective (through one ``torch.Generator``),
so the same seed, data and initial network give the same loss history. Network initialisation is
the caller's (seed it with ``torch.manual_seed`` before building the network).
"""

import copy
from types import ModuleType

import torch
from tqdm.auto import tqdm

from . import objectives

LR_SCHEDULES = ("constant", "cosine")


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
    weight_decay: float = 0.0,
    lr_schedule: str = "constant",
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
        weight_decay: Adam's L2 penalty (0 by default).
        lr_schedule: ``"constant"`` or ``"cosine"`` (from ``lr`` down to 0 at the last step,
            no warm-up).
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
    generator = torch.Generator().manual_seed(seed)
    optimizer = torch.optim.Adam(net.parameters(), lr=lr, weight_decay=weight_decay)
    scheduler = (
        torch.optim.lr_scheduler.CosineAnnealingLR(optimizer, T_max=steps)
        if lr_schedule == "cosine"
        else None
    )
    averaged = copy.deepcopy(net).requires_grad_(False) if ema is not None else None
    n, batch_size = obs.shape[0], min(batch_size, obs.shape[0])
    order, cursor = torch.randperm(n, generator=generator), 0
    history: list[float] = []
    net.train()
    bar = tqdm(range(steps), desc=f"fit {module.NAME}", disable=not progress, leave=False)
    for step in bar:
        if cursor + batch_size > n:
            order, cursor = torch.randperm(n, generator=generator), 0
        idx = order[cursor : cursor + batch_size]
        cursor += batch_size
        loss = module.loss(net, obs[idx], act[idx], generator=generator, **hparams)
        optimizer.zero_grad(set_to_none=True)
        loss.backward()
        optimizer.step()
        if scheduler is not None:
            scheduler.step()
        if averaged is not None:
            with torch.no_grad():
                for avg, param in zip(averaged.parameters(), net.parameters(), strict=True):
                    avg.lerp_(param, 1 - ema)
        history.append(loss.item())
        if progress and (step % 50 == 0 or step == steps - 1):
            bar.set_postfix(loss=f"{sum(history[-50:]) / len(history[-50:]):.4f}")
    if averaged is not None:
        net.load_state_dict(averaged.state_dict())
    net.eval()
    return history
