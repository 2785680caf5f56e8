"""Pieces every objective shares: the loss reduction, noise draws and argument checks.

Conventions (all objectives):
- ``obs`` is ``(B, obs_dim)``; ``act`` is ``(B, *act_shape)`` (a chunk of H actions of size A is
  ``(B, H, A)``). The network is called as ``net(obs, x, t)`` with ``x`` shaped like ``act`` and
  ``t`` of shape ``(B,)``.
- L2 = squared error summed over every action dimension (a chunk counts as H*A dimensions),
  L1 = absolute error summed likewise; ``loss`` returns these per-sample losses ``(B,)`` and the
  trainer averages them over the batch (``toyexp.gcp.train.fit``; ``fit_seeds`` per seed).
- Every random draw takes the caller's ``torch.Generator``: same generator state, same numbers.

The authors' public code (``shared/reference/authors-mip``, ``mip/losses.py``) reduces otherwise;
each objective's docstring states its exact conversion, and ``tests/test_authors_reference.py``
checks it on recorded runs of their code:
- their ``get_norm`` sums the error over the *last* axis only, and ``torch.mean`` then averages
  over the batch and the horizon: on a chunk ``(B, H, A)`` their loss is ours divided by H (equal
  on flat ``(B, A)`` actions). ``lmd_loss`` and ``ctm_loss`` average over every action dimension.
- every loss is multiplied by ``loss_scale`` (100 in ``mip/config.py``, 0.1 in their
  ``optimization_default.yaml``) before ``agent.py`` clips the gradient norm at
  ``grad_clip_norm`` = 10, so the clip acts at a gradient norm of 10 / loss_scale of the unscaled
  loss (0.1 or 100): the scale changes what clipping does (AdamW alone ignores it, up to eps).
Training can take their convention instead of ours: ``toyexp.gcp.train.OptimConfig(...,
loss_reduction="horizon_mean", loss_scale=...)``, as ``python -m minipusht train --preset paper``
does.
"""

from collections.abc import Sequence

import torch

NORMS = ("l1", "l2")
DEFAULT_T_STAR = 0.9


class AtLeast:
    """A set of NFE values ``{n, n+1, ...}`` that supports ``in`` and prints readably."""

    def __init__(self, low: int) -> None:
        self.low = low

    def __contains__(self, n: object) -> bool:
        return isinstance(n, int) and not isinstance(n, bool) and n >= self.low

    def __repr__(self) -> str:
        return f"any integer >= {self.low}"


def error(pred: torch.Tensor, target: torch.Tensor, norm: str) -> torch.Tensor:
    """Per-sample error summed over all non-batch dimensions.

    ``pred`` and ``target`` are ``(B, *act_shape)``; returns ``(B,)``.
    """
    if norm not in NORMS:
        raise ValueError(f"unknown norm {norm!r}; valid norms: {', '.join(NORMS)}")
    if pred.shape != target.shape:
        raise ValueError(f"prediction shape {tuple(pred.shape)} != target {tuple(target.shape)}")
    diff = pred - target
    per_sample = diff.abs() if norm == "l1" else diff.square()
    return per_sample.flatten(1).sum(dim=1)


def check_batch(obs: torch.Tensor, act: torch.Tensor) -> None:
    """Raise ``ValueError`` unless ``obs`` is ``(B, obs_dim)`` and ``act`` is ``(B, ...)``."""
    if obs.dim() != 2:
        raise ValueError(f"obs must be (B, obs_dim), got shape {tuple(obs.shape)}")
    if act.dim() < 2 or act.shape[0] != obs.shape[0]:
        raise ValueError(
            f"act must be (B, *act_shape) with the same B as obs {tuple(obs.shape)}, "
            f"got shape {tuple(act.shape)}"
        )


def action_shape(act_shape: int | Sequence[int]) -> tuple[int, ...]:
    """``3 -> (3,)``, ``(16, 2) -> (16, 2)``."""
    shape = (act_shape,) if isinstance(act_shape, int) else tuple(act_shape)
    if not shape or any(not isinstance(d, int) or d < 1 for d in shape):
        raise ValueError(f"act_shape must be a positive int or tuple of them, got {act_shape!r}")
    return shape


def choose(name: str, what: str, value, default, valid):
    """``value`` (or ``default`` when None) after checking it is in ``valid``.

    Used for ``nfe`` and ``noise``: ``ValueError`` naming the valid choices otherwise.
    """
    value = default if value is None else value
    if value not in valid:
        shown = valid if isinstance(valid, AtLeast) else ", ".join(map(str, valid))
        raise ValueError(f"{name}: invalid {what}={value!r}; valid: {shown}")
    return value


def initial_noise(
    noise: str, shape: Sequence[int], generator: torch.Generator | None, like: torch.Tensor
) -> torch.Tensor:
    """The sampler's ``z``: zeros for ``"zero"``, a Gaussian draw for ``"gaussian"``."""
    if noise == "zero":
        return torch.zeros(tuple(shape), dtype=like.dtype, device=like.device)
    return torch.randn(tuple(shape), generator=generator, dtype=like.dtype, device=like.device)


def at_time(net, obs: torch.Tensor, x: torch.Tensor, t: float) -> torch.Tensor:
    """``net(obs, x, t)`` with the scalar time ``t`` broadcast to a ``(B,)`` tensor."""
    return net(obs, x, torch.full((obs.shape[0],), float(t), dtype=obs.dtype, device=obs.device))


def check_variant(name: str, variant: str, variants: Sequence[str]) -> None:
    """``ValueError`` naming the valid variants unless ``variant`` is one of them."""
    if variant not in variants:
        raise ValueError(f"{name}: unknown variant {variant!r}; valid: {', '.join(variants)}")
