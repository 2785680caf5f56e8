"""MIP-Dagger (appendix "Additional Policy Parametrizations").

    argmin_theta  E [ || pi_theta(o, 0, 0) - t* a ||^2
                    + || pi_theta(o, t* sg(pi_theta(o, 0, 0)) + (1 - t*) z, t*) - a ||^2 ],
    z ~ N(0, I),  t* = 0.9

The second pass is trained on the interpolant between the first pass's (stop-gradient) output
and noise, instead of between the true action and noise: the two steps are partially coupled,
like data aggregation (hence the name). The paper finds it worse than MIP (claim C1).

Inference (unstated in the paper; the second pass is fed what it saw in training with z = 0):
p = pi(o, 0, 0), a_hat = pi(o, t* p, t*). Note p is trained to t* a, so the second input is
~ t*^2 a, exactly as in training. ``nfe = 1`` returns p / t*.

Draw order per call of ``loss``: z (shape of ``act``).

Taxonomy: stochasticity injection and supervised iteration, no distributional learning.
"""

import torch

from ._common import DEFAULT_T_STAR, action_shape, at_time, check_batch, choose, error

NAME = "mip_dagger"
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
) -> torch.Tensor:
    """|| pi(o,0,0) - t* a || + || pi(o, t* sg(pi(o,0,0)) + (1-t*) z, t*) - a ||."""
    check_batch(obs, act)
    z = torch.randn(act.shape, generator=generator, dtype=act.dtype, device=act.device)
    first = at_time(net, obs, torch.zeros_like(act), 0.0)
    second = at_time(net, obs, t_star * first.detach() + (1 - t_star) * z, t_star)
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
    """p = pi(o, 0, 0); a = pi(o, t* p, t*); ``nfe = 1`` returns p / t*.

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
    return first / t_star if nfe == 1 else at_time(net, obs, t_star * first, t_star)
