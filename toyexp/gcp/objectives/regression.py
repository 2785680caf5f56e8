"""Regression as single-step denoising (paper Eq. ``eq:regression``).

    pi_RCP = argmin_theta  E || pi_theta(o, I_0 = 0, t = 0) - a ||^2,      (o, a) ~ p_train

The network sees a zero action input at time 0, so it is an ordinary regression policy that
shares the generative policies' architecture (the paper's controlled comparison). Its population
optimum under L2 is the conditional mean E[a | o] (claim T1); under L1 it is the conditional
median. Inference is one network call with the same zero input.

The authors' public code: ``regression_loss`` is ours times ``loss_scale``, divided by H on a
chunk (``_common``); ``regression_sampler`` is ours.

Taxonomy: no distributional learning, no stochasticity injection, no supervised iteration.
"""

import torch

from ._common import action_shape, at_time, check_batch, choose, error

NAME = "regression"
COMPONENTS = {"distributional": False, "stochasticity": False, "supervised_iteration": False}
DEFAULT_NFE = 1
VALID_NFE = (1,)
NOISE_MODES = ("zero",)
DEFAULT_NOISE = "zero"


def loss(
    net, obs: torch.Tensor, act: torch.Tensor, *, generator=None, norm: str = "l2"
) -> torch.Tensor:
    """|| pi(o, 0, 0) - a || per sample, ``(B,)``. ``generator`` is unused (no noise)."""
    check_batch(obs, act)
    return error(at_time(net, obs, torch.zeros_like(act), 0.0), act, norm)


@torch.no_grad()
def sample(net, obs: torch.Tensor, act_shape, *, nfe=None, noise=None, generator=None):
    """a = pi(o, 0, 0). Deterministic; returns ``(B, *act_shape)``."""
    choose(NAME, "nfe", nfe, DEFAULT_NFE, VALID_NFE)
    choose(NAME, "noise", noise, DEFAULT_NOISE, NOISE_MODES)
    zeros = torch.zeros(
        (obs.shape[0], *action_shape(act_shape)), dtype=obs.dtype, device=obs.device
    )
    return at_time(net, obs, zeros, 0.0)
