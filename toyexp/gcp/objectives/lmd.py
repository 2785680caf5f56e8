"""Lagrangian map distillation, LMD (Boffi, Albergo and Vanden-Eijnden, "Flow Map Matching"), in
this project's times (t = 0 noise, t = 1 data; the map X_{s,t} and its network in ``_flowmap``).

The flow map of a velocity b solves the Lagrangian equation d/dt X_{s,t}(x) = b_t(X_{s,t}(x)),
X_{s,s}(x) = x. LMD fits a map to a *trained* flow's velocity b (the teacher) by that equation:

    argmin_theta  E || d/dt X_theta_{s,t}(I_s) - b_t(X_theta_{s,t}(I_s) | o) ||^2,
    I_s = s a + (1 - s) z,   z ~ N(0, I),   (s, t) uniform on 0 <= s <= t <= 1,
    X_theta_{s,t}(x) = x + (t - s) u_theta(o, x, s, t)

d/dt X and X come out of one ``torch.func.jvp`` of t -> X_{s,t}(I_s) along 1. The gradient
flows through both, through the teacher's input too (its weights stay fixed): pass a frozen
flow network, ``teacher.requires_grad_(False)``, as ``teacher=`` (``toyexp.gcp.train.fit`` forwards
it to ``loss``; ``sample`` needs no teacher). Training time is the flow's plus the map's; the
JVP and the backward pass through it make a step about 6 times flow's (on the toy tasks the
total is 3.6-4.7 times MIP's, ``toyexp/results/README.md``). At t = s
the loss is || u(o, I_s, s, s) - b_s(I_s) ||^2: velocity distillation. Flow map matching samples
(s, t) on the whole square (maps backward in time too); only s <= t is used here.
Sampling jumps with the learned map: x_{k+1} = X_{k/n,(k+1)/n}(x_k) from x_0 = z, 2 jumps by
default, any n >= 1 valid.

Draw order per call of ``loss``: z (shape of ``act``), then the (2, B) time pair.

The authors' public code: ``lmd_loss`` is ours times ``loss_scale``, divided by the number of
action dimensions (H A on a chunk), as it averages the squared error where ours sums, fed
s = max(s, t - delta_t): it caps t - s at a ``delta_t`` that their Push-T training ramps from
``min_value`` 0 to ``max_value`` 1 (a warm-up schedule). ``flow_map_sampler`` is ours.

How it differs from MIP: it needs a trained flow first and a continuum of (s, t), and its optimum
is the teacher's ODE map, so 2-jump samples follow the teacher's a | o (claim S1); MIP trains
once, at two fixed noise levels, to a conditional mean. Taxonomy: distributional learning and
stochasticity injection. Not supervised iteration in the paper's sense: no step regresses onto
a data target; each is held to the teacher's ODE along the map's own output.
"""

import torch

from . import _flowmap
from ._common import AtLeast, action_shape, check_batch, choose, error, initial_noise

NAME = "lmd"
COMPONENTS = {"distributional": True, "stochasticity": True, "supervised_iteration": False}
DEFAULT_NFE = 2
VALID_NFE = AtLeast(1)
NOISE_MODES = ("gaussian", "zero")
DEFAULT_NOISE = "gaussian"
TRAIN_PASSES = 2  # network passes per training step (toyexp.gcp.objectives)
OBS_EXTRA = _flowmap.OBS_EXTRA
TEACHER = "flow"


def loss(
    net,
    obs: torch.Tensor,
    act: torch.Tensor,
    *,
    teacher=None,
    generator=None,
    norm: str = "l2",
) -> torch.Tensor:
    """|| d/dt X_{s,t}(I_s) - b_t(X_{s,t}(I_s)) || with b the teacher's velocity.

    ``teacher``: a trained flow network ``teacher(obs, x, t)``, required."""
    _flowmap.require_teacher(NAME, teacher)
    check_batch(obs, act)
    z = torch.randn(act.shape, generator=generator, dtype=act.dtype, device=act.device)
    s, t = _flowmap.time_pair(act.shape[0], generator, act)
    s_ = _flowmap.column(s, act)
    x = s_ * act + (1 - s_) * z

    def map_to(t):
        return _flowmap.flow_map(net, obs, x, s, t)

    x_t, dx_dt = torch.func.jvp(map_to, (t,), (torch.ones_like(t),))
    return error(dx_dt, teacher(obs, x_t, t), norm)


@torch.no_grad()
def sample(net, obs: torch.Tensor, act_shape, *, nfe=None, noise=None, generator=None):
    """``nfe`` jumps of the learned map from z ~ N(0, I) (or z = 0)."""
    nfe = choose(NAME, "nfe", nfe, DEFAULT_NFE, VALID_NFE)
    noise = choose(NAME, "noise", noise, DEFAULT_NOISE, NOISE_MODES)
    shape = (obs.shape[0], *action_shape(act_shape))
    return _flowmap.integrate(net, obs, initial_noise(noise, shape, generator, obs), nfe)
