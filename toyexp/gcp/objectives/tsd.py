"""Two-step denoising, TSD (paper Eq. ``eq:tsd``; appendix "Additional Policy Parametrizations").

Main text (``variant="main"``, the default):

    argmin_theta  E [ || pi_theta(o, I_0 = z, t = 0) - I_t* / t* ||^2
                    + || pi_theta(o, I_t*, t*) - a ||^2 ]
    I_t* = t* a + (1 - t*) z  (one z in both terms),  t* = 0.9
    sampling:  a0_hat = pi(o, z, 0),   a_hat = pi(o, t* a0_hat + (1 - t*) z, t*),   z ~ N(0, I)

Appendix (``variant="appendix"``): the first pass is trained to t* a and fed back through a
stop-gradient, the second pass on that output plus noise:

    argmin_theta  E [ || pi_theta(o, z, 0) - t* a ||^2
                    + || pi_theta(o, sg(pi_theta(o, z, 0)) + (1 - t*) z, t*) - a ||^2 ]
    sampling (second pass fed what it saw in training):  p = pi(o, z, 0),
             a_hat = pi(o, p + (1 - t*) z, t*)

Noise is used at inference (``DEFAULT_NOISE = "gaussian"``), yet neither objective fits a
distribution: both are sums of regressions (claim T4). A consequence of the main text as printed:
the first pass sees z, so its optimum is E[a | o] + ((1 - t*) / t*) z, and the sampling input
t* a0_hat + (1 - t*) z = t* E[a | o] + 2 (1 - t*) z carries twice the training noise.

Which version the paper's figures used is not stated. The appendix is introduced as the formal
description of the training of all variants, so the ablation tables likely used it.

The authors' public code is a third version, documented here but not implemented: ``tsd_loss``
trains the first pass from z to a + (1 - t*) z' with an independent z', the second on
a + (1 - t*) z', with its terms weighted 1/t*^2 and 1/(1 - t*)^2 (L2) or 1/t* and 1/(1 - t*)
(L1), times ``loss_scale``, divided by H on a chunk (``_common``). Their sampler,
``mip_sampler``, is ours at ``variant="appendix"`` with ``noise="zero"``: a zero first input,
and the first output fed to the second pass unscaled.

``nfe = 1`` returns the first pass as an action estimate: as is for "main" (trained to
I_t* / t*), divided by t* for "appendix" (trained to t* a).

Draw order per call of ``loss``: z (shape of ``act``). Sampling with ``noise="gaussian"`` draws one
z and uses it in both passes; ``"zero"`` sets z = 0.

Taxonomy: stochasticity injection and supervised iteration, no distributional learning.
"""

import torch

from ._common import (
    DEFAULT_T_STAR,
    action_shape,
    at_time,
    check_batch,
    check_variant,
    choose,
    error,
    initial_noise,
)

NAME = "tsd"
COMPONENTS = {"distributional": False, "stochasticity": True, "supervised_iteration": True}
DEFAULT_NFE = 2
VALID_NFE = (1, 2)
NOISE_MODES = ("gaussian", "zero")
DEFAULT_NOISE = "gaussian"
TRAIN_PASSES = 2  # network passes per training step (toyexp.gcp.objectives)
VARIANTS = ("main", "appendix")


def loss(
    net,
    obs: torch.Tensor,
    act: torch.Tensor,
    *,
    generator=None,
    norm: str = "l2",
    t_star: float = DEFAULT_T_STAR,
    variant: str = "main",
) -> torch.Tensor:
    """Main: || pi(o,z,0) - I_t*/t* || + || pi(o,I_t*,t*) - a ||; appendix: see module docstring."""
    check_batch(obs, act)
    check_variant(NAME, variant, VARIANTS)
    z = torch.randn(act.shape, generator=generator, dtype=act.dtype, device=act.device)
    first = at_time(net, obs, z, 0.0)
    if variant == "main":
        interpolant = t_star * act + (1 - t_star) * z
        second = at_time(net, obs, interpolant, t_star)
        return error(first, interpolant / t_star, norm) + error(second, act, norm)
    second = at_time(net, obs, first.detach() + (1 - t_star) * z, t_star)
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
    variant: str = "main",
    perturb=None,
):
    """Two passes sharing one z; see the module docstring for each variant's second input.

    ``perturb`` (for studies, e.g. ``minipusht.studies.stabilise``): a callable applied to the first
    pass's output before anything uses it (the second pass, or the ``nfe = 1`` read-out).
    """
    nfe = choose(NAME, "nfe", nfe, DEFAULT_NFE, VALID_NFE)
    noise = choose(NAME, "noise", noise, DEFAULT_NOISE, NOISE_MODES)
    check_variant(NAME, variant, VARIANTS)
    z = initial_noise(noise, (obs.shape[0], *action_shape(act_shape)), generator, obs)
    first = at_time(net, obs, z, 0.0)
    first = first if perturb is None else perturb(first)
    if variant == "main":
        return first if nfe == 1 else at_time(net, obs, t_star * first + (1 - t_star) * z, t_star)
    return first / t_star if nfe == 1 else at_time(net, obs, first + (1 - t_star) * z, t_star)
