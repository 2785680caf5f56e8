"""MIP-Obs: noise injected into the observation instead of the first pass's action input
(appendix "Additional Noise Injection Methods").

    argmin_theta  E [ || pi_theta(o + (1 - t*) z_o, 0, 0) - t* a ||^2
                    + || pi_theta(o, I_t*, t*) - a ||^2 ],
    I_t* = t* a + (1 - t*) z,   z_o ~ N(0, I_obs),  z ~ N(0, I_act),  t* = 0.9

The first pass predicts t* a from a perturbed observation; the second pass is MIP's (decoupled,
trained on the true interpolant). The paper perturbs "at observation embedding space with
normalized features", which the shared protocol ``net(obs, x, t)`` cannot reach; here the
*normalised observation* is perturbed instead, with scale ``obs_noise`` (default 1 - t*).
The observation and action noises have different sizes, so they are independent draws.

Inference (unstated in the paper; the second pass is fed what it saw in training with z = 0):
the observation is not perturbed, p = pi(o, 0, 0) ~ t* a stands in for I_t* = t* a + 0, and
a_hat = pi(o, p, t*). ``nfe = 1`` returns p / t*. The paper finds this variant degrades
performance (claim C3).

Draw order per call of ``loss``: z_o (shape of ``obs``), then z (shape of ``act``).

The authors' public code: ``mip_origin_loss`` is ours at ``obs_noise=0`` with the terms weighted
1/t*^2 and 1/(1 - t*)^2 (L2) or 1/t* and 1/(1 - t*) (L1), times ``loss_scale``, divided by H on a
chunk (``_common``), and ``mip_sampler`` is ours. Their comments pair that loss with
``mip_origin_sampler`` instead, which feeds t* p ~ t*^2 a where training had ~ t* a (``mip``).

Taxonomy: stochasticity injection and supervised iteration, no distributional learning.
"""

import torch

from ._common import DEFAULT_T_STAR, action_shape, at_time, check_batch, choose, error

NAME = "mip_obs"
COMPONENTS = {"distributional": False, "stochasticity": True, "supervised_iteration": True}
DEFAULT_NFE = 2
VALID_NFE = (1, 2)
NOISE_MODES = ("zero",)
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
    obs_noise: float | None = None,
) -> torch.Tensor:
    """|| pi(o + s z_o, 0, 0) - t* a || + || pi(o, t* a + (1-t*) z, t*) - a ||, s = obs_noise."""
    check_batch(obs, act)
    obs_noise = 1 - t_star if obs_noise is None else obs_noise
    z_obs = torch.randn(obs.shape, generator=generator, dtype=obs.dtype, device=obs.device)
    z = torch.randn(act.shape, generator=generator, dtype=act.dtype, device=act.device)
    first = at_time(net, obs + obs_noise * z_obs, torch.zeros_like(act), 0.0)
    second = at_time(net, obs, t_star * act + (1 - t_star) * z, t_star)
    return error(first, t_star * act, norm) + error(second, act, norm)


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
    """p = pi(o, 0, 0); a = pi(o, p, t*); ``nfe = 1`` returns p / t*.

    ``perturb`` (for studies, e.g. ``minipusht.studies.stabilise``): a callable applied to the first
    pass's output before anything uses it (the second pass, or the ``nfe = 1`` read-out).
    """
    nfe = choose(NAME, "nfe", nfe, DEFAULT_NFE, VALID_NFE)
    choose(NAME, "noise", noise, DEFAULT_NOISE, NOISE_MODES)
    zeros = torch.zeros(
        (obs.shape[0], *action_shape(act_shape)), dtype=obs.dtype, device=obs.device
    )
    first = at_time(net, obs, zeros, 0.0)
    first = first if perturb is None else perturb(first)
    return first / t_star if nfe == 1 else at_time(net, obs, first, t_star)
