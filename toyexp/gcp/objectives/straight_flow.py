"""Straight flow, SF (paper Eq. ``eq:straight_flow``): regression plus stochasticity injection.

    pi_SF = argmin_theta  E || pi_theta(o, I_0 = z, t = 0) - a ||^2,   z ~ N(0, I)

The network predicts the action from pure noise at t = 0. Because z is independent of a, the
population optimum ignores z and is the conditional mean E[a | o], exactly as for regression
(claim T2): SF isolates the effect of injecting noise during training. Inference (Section 4):
one call, a = pi(o, z, 0), with z = 0 by default ("we set I_0 = 0 at inference time").

Multi-step sampling (``nfe`` > 1) is the appendix's integrator for "MIP without t conditioning",
on the grid s_k = k / nfe starting from a_0 = z:

    a_t = ((t - s) / (1 - s)) pi_theta(o, s * a_s) + ((1 - t) / (1 - s)) a_s

implemented as printed: the network gets ``s * a_s`` as its action input and, having been trained
only at t = 0, always t = 0. At the population optimum the network ignores its action input, so
every step returns E[a | o] and more steps cannot help (the paper's "SF gains nothing from more
steps", claim C1). With ``nfe = 1`` the integrator reduces to pi(o, 0, 0), which is the one-call
rule with z = 0.

Draw order per call of ``loss``: z (shape of ``act``); with ``interpolant_input=True``, z then t.

``interpolant_input=True`` is the model the authors' toy code calls "straight flow" (not
Section 4's SF, and not one of the paper's versions, hence not a ``variant``): the network is
trained to predict a from the interpolant I_t = t a + (1 - t) z at t ~ U[0, 1] while its time
input stays 0, || pi_theta(o, I_t, 0) - a ||, and sampling runs the integrator above with the
network fed a_s itself (the kind of input it saw in training) instead of s * a_s. Its optimum is
E[a | o, I_t = x] averaged over the unknown t, a denoiser rather than the conditional mean.

The authors' public code: ``straight_flow_loss`` is ours times ``loss_scale``, divided by H on a
chunk (``_common``), and ``regression_sampler`` is ours at ``nfe = 1`` with z = 0 (they have no
multi-step SF sampler and no ``interpolant_input`` loss).

Taxonomy: stochasticity injection only.
"""

import torch

from ._common import AtLeast, action_shape, at_time, check_batch, choose, error, initial_noise

NAME = "straight_flow"
COMPONENTS = {"distributional": False, "stochasticity": True, "supervised_iteration": False}
DEFAULT_NFE = 1
VALID_NFE = AtLeast(1)
NOISE_MODES = ("zero", "gaussian")
DEFAULT_NOISE = "zero"
# ``straight_flow[toy_code]``: the authors' toy code's "straight flow" (see above)
NAMED_OPTIONS = {"toy_code": {"interpolant_input": True}}


def loss(
    net,
    obs: torch.Tensor,
    act: torch.Tensor,
    *,
    generator=None,
    norm: str = "l2",
    interpolant_input: bool = False,
) -> torch.Tensor:
    """|| pi(o, z, 0) - a || with z ~ N(0, I); || pi(o, I_t, 0) - a || if ``interpolant_input``."""
    check_batch(obs, act)
    z = torch.randn(act.shape, generator=generator, dtype=act.dtype, device=act.device)
    if interpolant_input:
        t = torch.rand(act.shape[0], generator=generator, dtype=act.dtype, device=act.device)
        t_ = t.view(-1, *([1] * (act.dim() - 1)))
        z = t_ * act + (1 - t_) * z
    return error(at_time(net, obs, z, 0.0), act, norm)


@torch.no_grad()
def sample(
    net,
    obs: torch.Tensor,
    act_shape,
    *,
    nfe=None,
    noise=None,
    generator=None,
    interpolant_input: bool = False,
):
    """One call pi(o, z, 0) for ``nfe = 1``; the appendix integrator from a_0 = z otherwise
    (network input ``a_s`` instead of ``s * a_s`` when ``interpolant_input``)."""
    nfe = choose(NAME, "nfe", nfe, DEFAULT_NFE, VALID_NFE)
    noise = choose(NAME, "noise", noise, DEFAULT_NOISE, NOISE_MODES)
    z = initial_noise(noise, (obs.shape[0], *action_shape(act_shape)), generator, obs)
    if nfe == 1:
        return at_time(net, obs, z, 0.0)
    a = z
    for k in range(nfe):
        s, t = k / nfe, (k + 1) / nfe
        x = a if interpolant_input else s * a
        a = (t - s) / (1 - s) * at_time(net, obs, x, 0.0) + (1 - t) / (1 - s) * a
    return a
