"""MeanFlow, a flow map trained from scratch (Geng et al. 2025, "Mean Flows for One-step
Generative Modeling"), in this project's times (t = 0 noise, t = 1 data; see ``_flowmap``).

The average velocity u(x_s, s, t) = (1 / (t - s)) int_s^t b_r(x_r) dr of flow's ODE satisfies
the MeanFlow identity (differentiate (t - s) u = x_t - x_s in s along the trajectory):

    u(x_s, s, t) = b_s(x_s) + (t - s) d/ds u(x_s, s, t),
    d/ds u = (du/dx) b_s + du/ds    (a Jacobian-vector product with tangent (b_s, 1, 0))

MeanFlow regresses u onto that right-hand side with flow's conditional velocity a - z in place
of b_s and a stop-gradient on the whole target:

    argmin_theta  E || u_theta(o, I_s, s, t) - sg( (a - z) + (t - s) JVP ) ||^2,
    I_s = s a + (1 - s) z,  z ~ N(0, I),  (s, t) uniform on s <= t, and t = s for a fraction
    ``equal_fraction`` = 0.75 of the batch (there the loss is flow matching)

with JVP = ``torch.func.jvp`` of (x, s, t) -> u_theta(o, x, s, t) along (a - z, 1, 0), and u's
network holding t in its time slot, s in the gap column (``_flowmap``, ``slot="t"``). The
target is linear in a - z, so its conditional mean uses b_s: the identity holds at the optimum.
Geng et al.'s (s, t) are (t, r) in their notation with time reversed; they sample times from a
logit-normal law and weight the loss adaptively; here times are uniform and the loss plain.
No teacher: one training stage, but the JVP makes a step about 4 times flow's (on the toy
tasks 1.9-2.1 times MIP's training time, ``toyexp/results/README.md``), and the target's own
derivative wants a small step size (the bimodal toy trains at lr 1e-3, not 2e-3).
Sampling jumps with the learned map (``_flowmap``): x_{k+1} = x_k + (1/n) u(o, x_k, k/n, (k+1)/n)
from x_0 = z, 2 jumps by default, any n >= 1 valid.

Draw order per call of ``loss``: z (shape of ``act``), the (2, B) time pair, then (B,) uniforms
deciding t = s.

The authors' public code: ``mf_loss`` is ``flow``'s loss at its own t plus ours at
``equal_fraction=0``, one z for both, times ``loss_scale``, divided by H on a chunk
(``_common``), fed s = max(s, t - delta_t) (``delta_t`` as in ``lmd``). It writes the identity
for X = x + (t - s) u, d/ds X + (dX/dx)(a - z) = 0, whose residual is minus ours, with a
stop-gradient on the x-derivative only: the values agree, and their gradient flows through the
u and d/ds u of the target. ``flow_map_sampler`` is ours.

How it differs from MIP: the target is a continuum of noise levels (every s, every gap t - s)
and a self-referential JVP target, whose optimum is the map of flow's ODE, so 2-jump samples
follow a | o (claim S1); MIP regresses onto a at two fixed inputs, and its optimum is a
conditional mean. Taxonomy: distributional learning and stochasticity injection. Not supervised
iteration in the paper's sense: a jump's target is the network's own derivative, not a fixed
regression target (only the t = s fraction is), and no pass is supervised on what it is fed at
inference.
"""

import torch

from . import _flowmap
from ._common import AtLeast, action_shape, check_batch, choose, error, initial_noise

NAME = "meanflow"
COMPONENTS = {"distributional": True, "stochasticity": True, "supervised_iteration": False}
DEFAULT_NFE = 2
VALID_NFE = AtLeast(1)
NOISE_MODES = ("gaussian", "zero")
DEFAULT_NOISE = "gaussian"
TRAIN_PASSES = 2  # network passes per training step (toyexp.gcp.objectives)
OBS_EXTRA = _flowmap.OBS_EXTRA
TIME_SLOT = "t"


def loss(
    net,
    obs: torch.Tensor,
    act: torch.Tensor,
    *,
    generator=None,
    norm: str = "l2",
    equal_fraction: float = 0.75,
) -> torch.Tensor:
    """|| u(o, I_s, s, t) - sg(a - z + (t - s) d/ds u) || with the JVP along (a - z, 1, 0)."""
    check_batch(obs, act)
    z = torch.randn(act.shape, generator=generator, dtype=act.dtype, device=act.device)
    s, t = _flowmap.time_pair(act.shape[0], generator, act)
    equal = torch.rand(s.shape, generator=generator, dtype=s.dtype, device=s.device)
    t = torch.where(equal < equal_fraction, s, t)
    s_ = _flowmap.column(s, act)
    x, v = s_ * act + (1 - s_) * z, act - z

    def average_velocity(x, s, t):
        return _flowmap.velocity(net, obs, x, s, t, TIME_SLOT)

    tangents = (v, torch.ones_like(s), torch.zeros_like(t))
    u, du_ds = torch.func.jvp(average_velocity, (x, s, t), tangents)
    target = v + _flowmap.column(t - s, act) * du_ds
    return error(u, target.detach(), norm)


@torch.no_grad()
def sample(net, obs: torch.Tensor, act_shape, *, nfe=None, noise=None, generator=None):
    """``nfe`` jumps of the learned map from z ~ N(0, I) (or z = 0)."""
    nfe = choose(NAME, "nfe", nfe, DEFAULT_NFE, VALID_NFE)
    noise = choose(NAME, "noise", noise, DEFAULT_NOISE, NOISE_MODES)
    shape = (obs.shape[0], *action_shape(act_shape))
    return _flowmap.integrate(net, obs, initial_noise(noise, shape, generator, obs), nfe, TIME_SLOT)
