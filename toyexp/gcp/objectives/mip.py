"""Minimal Iterative Policy, MIP (paper Eqs. ``eq:mip_training`` and ``eq:pimip_inference``).

    pi_MIP = argmin_theta  E [ || pi_theta(o, I_0 = 0, t = 0) - a ||^2
                             + || pi_theta(o, I_t*, t*) - a ||^2 ],
             I_t* = t* a + (1 - t*) z,   z ~ N(0, I),   t* = 0.9

    inference:  a0_hat = pi(o, 0, 0),   a_hat = pi(o, t* a0_hat, t*)

Two supervised passes of one network: the first is plain regression (optimum E[a | o]); the
second learns to denoise a lightly noised action, E[a | o, I_t* = x]. Noise enters only in
training, so the policy is deterministic (claim T4). At inference the second pass is fed what it
was trained on with z = 0 and the first pass's output in place of a. For a unimodal a | o the
full output is E[a | o]; for a bimodal a | o, t* a0_hat = t* E[a | o] lies between the modes,
where the second pass saw little or no data (claim T3).

``nfe = 1`` returns the first pass (an action estimate trained to a). ``noise="gaussian"`` adds
(1 - t*) z to the second input, an option for studies; the paper's rule is ``"zero"``.

Draw order per call of ``loss``: z (shape of ``act``).

The authors' public code differs. Their ``mip_loss`` is ours fed z + a in place of z, with the
terms weighted 1/t*^2 and 1/(1 - t*)^2 (L2) or 1/t* and 1/(1 - t*) (L1), times ``loss_scale``,
divided by H on a chunk (``_common``): its interpolant is a + (1 - t*) z (no t* on a), and its
second pass weighs 81x (L2) or 9x (L1) more than the first. Their default sampler,
``mip_sampler``, feeds a0_hat unscaled (``mip_obs``'s rule); ``mip_origin_sampler`` is ours.
The "original form" their comments offer, ``mip_origin_loss`` (``mip_obs`` at
``obs_noise=0``) with ``mip_origin_sampler``, feeds t* a0_hat ~ t*^2 a to a second pass trained
on ~ t* a. Here the paper's equation, equal weights, is the default.

Taxonomy: stochasticity injection and supervised iteration, no distributional learning.
"""

import torch

from ._common import DEFAULT_T_STAR, action_shape, at_time, check_batch, choose, error

NAME = "mip"
COMPONENTS = {"distributional": False, "stochasticity": True, "supervised_iteration": True}
DEFAULT_NFE = 2
VALID_NFE = (1, 2)
NOISE_MODES = ("zero", "gaussian")
DEFAULT_NOISE = "zero"
TRAIN_PASSES = 2  # network passes per training step (toyexp.gcp.objectives)


def loss(
    net,
    obs: torch.Tensor,
    act: torch.Tensor,
    *,
    generator=None,
    norm: str = "l2",
    t_star: float = DEFAULT_T_STAR,
) -> torch.Tensor:
    """|| pi(o, 0, 0) - a || + || pi(o, t* a + (1 - t*) z, t*) - a ||."""
    check_batch(obs, act)
    z = torch.randn(act.shape, generator=generator, dtype=act.dtype, device=act.device)
    first = at_time(net, obs, torch.zeros_like(act), 0.0)
    second = at_time(net, obs, t_star * act + (1 - t_star) * z, t_star)
    return error(first, act, norm) + error(second, act, norm)


@torch.no_grad()
def sample(
    net,
    obs: torch.Tensor,
    act_shape,
    *,
    nfe=None,
    noise=None,
    generator=None,
    t_star: float = DEFAULT_T_STAR,
    perturb=None,
):
    """a0 = pi(o, 0, 0); a = pi(o, t* a0 + (1 - t*) z, t*) with z = 0 by default.

    ``perturb`` (for studies, e.g. ``minipusht.studies.stabilise``): a callable applied to the first
    pass's output before anything uses it (the second pass, or the ``nfe = 1`` read-out).
    """
    nfe = choose(NAME, "nfe", nfe, DEFAULT_NFE, VALID_NFE)
    noise = choose(NAME, "noise", noise, DEFAULT_NOISE, NOISE_MODES)
    zeros = torch.zeros(
        (obs.shape[0], *action_shape(act_shape)), dtype=obs.dtype, device=obs.device
    )
    a0 = at_time(net, obs, zeros, 0.0)
    a0 = a0 if perturb is None else perturb(a0)
    if nfe == 1:
        return a0
    x = t_star * a0
    if noise == "gaussian":
        x = x + (1 - t_star) * torch.randn(
            a0.shape, generator=generator, dtype=a0.dtype, device=a0.device
        )
    return at_time(net, obs, x, t_star)
