"""MIP-Dagger-Obs: MIP-Dagger with the first pass's observation perturbed (appendix
"Additional Noise Injection Methods").

    argmin_theta  E [ || p - t* a ||^2 + || pi_theta(o, t* sg(p) + (1 - t*) z, t*) - a ||^2 ],
    p = pi_theta(o + (1 - t*) z_o, 0, 0),
    z_o ~ N(0, I_obs),  z ~ N(0, I_act),  t* = 0.9

(The printed equation has an unbalanced parenthesis, "+ 1-t*)z"; the reading above, the
MIP-Dagger second input, is the only one that parses.) One perturbed first pass serves both
terms. As for MIP-Obs, the paper perturbs observation embeddings, which ``net(obs, x, t)`` cannot
reach: the normalised observation is perturbed instead, with scale ``obs_noise`` (default 1 - t*).

Inference (unstated in the paper; the second pass is fed what it saw in training with z = 0 and
an unperturbed observation): p = pi(o, 0, 0), a_hat = pi(o, t* p, t*). ``nfe = 1`` returns p / t*.
The paper finds this variant collapses to zero success on its tasks (claim C3).

Draw order per call of ``loss``: z_o (shape of ``obs``), then z (shape of ``act``).

Taxonomy: stochasticity injection and supervised iteration, no distributional learning.
"""

import torch

from . import mip_dagger
from ._common import DEFAULT_T_STAR, at_time, check_batch, choose, error

NAME = "mip_dagger_obs"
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
    """|| p - t* a || + || pi(o, t* sg(p) + (1-t*) z, t*) - a ||, p = pi(o + s z_o, 0, 0)."""
    check_batch(obs, act)
    obs_noise = 1 - t_star if obs_noise is None else obs_noise
    z_obs = torch.randn(obs.shape, generator=generator, dtype=obs.dtype, device=obs.device)
    z = torch.randn(act.shape, generator=generator, dtype=act.dtype, device=act.device)
    first = at_time(net, obs + obs_noise * z_obs, torch.zeros_like(act), 0.0)
    second = at_time(net, obs, t_star * first.detach() + (1 - t_star) * z, t_star)
    return error(first, t_star * act, norm) + error(second, act, norm)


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
    """MIP-Dagger's inference (the perturbation is training-only): a = pi(o, t* p, t*).

    ``perturb`` (for studies): applied to p before anything uses it, as in ``mip_dagger``.
    """
    choose(NAME, "nfe", nfe, DEFAULT_NFE, VALID_NFE)
    choose(NAME, "noise", noise, DEFAULT_NOISE, NOISE_MODES)
    return mip_dagger.sample(
        net, obs, act_shape, nfe=nfe, noise=noise, t_star=t_star, perturb=perturb
    )
