"""MIP without intermediate supervision, MIP-NoSupervision (appendix "Additional Policy
Parametrizations").

As printed (``variant="printed"``, the default):

    argmin_theta  E || pi_theta(o, t* sg(pi_theta(o, 0, 0)) + (1 - t*) z, t*) - a ||^2,
    z ~ N(0, I),  t* = 0.9

Only the second pass has a target. With the stop-gradient the first pass gets no training
signal of its own: its output p = pi(o, 0, 0) changes only because it shares weights with the
second pass, which learns to predict a from o and a noised copy of an uninformative p.
``variant="end_to_end"`` removes the stop-gradient, so the loss trains the two passes jointly
as one deeper network (gradients flow through p) while p itself still has no target.

Inference (unstated in the paper; the second pass is fed what it saw in training with z = 0):
p = pi(o, 0, 0), a_hat = pi(o, t* p, t*). ``nfe = 1`` returns p as is: it is *not* an action
estimate (nothing trains it to be one) and is offered only to show that.

Taxonomy: the paper is inconsistent. A remark in Section 4.2 says the variant keeps both
stochasticity injection and iterative computation; the appendix says it removes the intermediate
supervision that component 3 ("supervised iterative computation": supervision at every step)
requires. We follow the definition of component 3: stochasticity injection only.

Draw order per call of ``loss``: z (shape of ``act``).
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

NAME = "mip_nosup"
COMPONENTS = {"distributional": False, "stochasticity": True, "supervised_iteration": False}
DEFAULT_NFE = 2
VALID_NFE = (1, 2)
NOISE_MODES = ("zero",)
DEFAULT_NOISE = "zero"
TRAIN_PASSES = 2  # network passes per training step (toyexp.gcp.objectives)
VARIANTS = ("printed", "end_to_end")


def loss(
    net,
    obs: torch.Tensor,
    act: torch.Tensor,
    *,
    generator=None,
    norm: str = "l2",
    t_star: float = DEFAULT_T_STAR,
    variant: str = "printed",
) -> torch.Tensor:
    """|| pi(o, t* sg(pi(o,0,0)) + (1-t*) z, t*) - a || (no sg for ``end_to_end``)."""
    check_batch(obs, act)
    check_variant(NAME, variant, VARIANTS)
    z = torch.randn(act.shape, generator=generator, dtype=act.dtype, device=act.device)
    first = at_time(net, obs, torch.zeros_like(act), 0.0)
    if variant == "printed":
        first = first.detach()
    return error(at_time(net, obs, t_star * first + (1 - t_star) * z, t_star), act, norm)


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
    variant: str = "printed",
    perturb=None,
):
    """p = pi(o, 0, 0); a = pi(o, t* p, t*); ``nfe = 1`` returns the unsupervised p.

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
    return first if nfe == 1 else at_time(net, obs, t_star * first, t_star)
