"""Residual regression, RR (Section 4.1 and appendix Eq. ``eq:residual_regression``).

Main text (``variant="main"``, the default): MIP with I_t* replaced by its expectation over z,
E[I_t*] = t* a, which keeps supervised iteration and removes all noise:

    argmin_theta  E [ || pi_theta(o, 0, 0) - a ||^2 + || pi_theta(o, t* a, t*) - a ||^2 ]
    inference:  a0_hat = pi(o, 0, 0),   a_hat = pi(o, t* a0_hat, t*)

Appendix (``variant="appendix"``): the first pass is trained to t* a and the second pass is fed
the first pass's own output through a stop-gradient, so it learns to correct it:

    argmin_theta  E [ || pi_theta(o, 0, 0) - t* a ||^2
                    + || pi_theta(o, sg(pi_theta(o, 0, 0)), t*) - a ||^2 ]
    inference:  p = pi(o, 0, 0),   a_hat = pi(o, p, t*)

The paper leaves RR's inference unstated; both rules above feed the second pass exactly what it
saw in training, with the first pass's output in place of its training value. Which version the
paper's figures used is not stated; the appendix presents MIP-Dagger as lying "between MIP and
RR", partially coupled, which fits the fully coupled appendix version, so the ablation tables
likely used it.

In the main-text version the second pass only ever sees the clean point t* a: any error of the
first pass moves its input off that point, where it had no supervision (the brittleness that
claim A4 attributes to the missing noise).

``nfe = 1`` returns the first pass as an action estimate: as is for "main" (trained to a),
divided by t* for "appendix" (trained to t* a). No random draws: ``generator`` is unused.

Taxonomy: supervised iteration only.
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
)

NAME = "residual_regression"
COMPONENTS = {"distributional": False, "stochasticity": False, "supervised_iteration": True}
DEFAULT_NFE = 2
VALID_NFE = (1, 2)
NOISE_MODES = ("zero",)
DEFAULT_NOISE = "zero"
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
    """Main: || pi(o,0,0) - a || + || pi(o,t* a,t*) - a ||; appendix: see module docstring."""
    check_batch(obs, act)
    check_variant(NAME, variant, VARIANTS)
    first = at_time(net, obs, torch.zeros_like(act), 0.0)
    if variant == "main":
        second = at_time(net, obs, t_star * act, t_star)
        return error(first, act, norm) + error(second, act, norm)
    second = at_time(net, obs, first.detach(), t_star)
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
    """Main: pi(o, t* a0, t*); appendix: pi(o, p, t*); ``nfe = 1`` returns the first pass.

    ``perturb`` (for studies, e.g. ``minipusht.studies.stabilise``): a callable applied to the first
    pass's output before anything uses it (the second pass, or the ``nfe = 1`` read-out).
    """
    nfe = choose(NAME, "nfe", nfe, DEFAULT_NFE, VALID_NFE)
    choose(NAME, "noise", noise, DEFAULT_NOISE, NOISE_MODES)
    check_variant(NAME, variant, VARIANTS)
    zeros = torch.zeros(
        (obs.shape[0], *action_shape(act_shape)), dtype=obs.dtype, device=obs.device
    )
    first = at_time(net, obs, zeros, 0.0)
    first = first if perturb is None else perturb(first)
    if variant == "main":
        return first if nfe == 1 else at_time(net, obs, t_star * first, t_star)
    return first / t_star if nfe == 1 else at_time(net, obs, first, t_star)
