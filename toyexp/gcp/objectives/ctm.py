"""Consistency trajectory model, CTM (Kim et al. 2023, "Consistency Trajectory Models: Learning
Probability Flow ODE Trajectory of Diffusion"), in this project's times (t = 0 noise, t = 1
data; the map X_{s,t} and its network in ``_flowmap``).

CTM distils a *trained* flow (the teacher, velocity b) into a map that jumps from any time s to
any later t. The student's jump must agree with a target that first follows the teacher's ODE
from s to an intermediate time r, then jumps from r to t with the student's own stop-gradient
copy:

    argmin_theta  E [ || X_theta_{s,t}(I_s) - sg(X_theta_{r,t}(Solve_b(I_s; s -> r))) ||^2
                    + lambda || u_theta(o, I_s, s, s) - (a - z) ||^2 ],
    I_s = s a + (1 - s) z,  z ~ N(0, I),  (s, t) uniform on s <= t,  r = s + h (t - s),
    h ~ U[0, 1],  X_theta_{s,t}(x) = x + (t - s) u_theta(o, x, s, t)

Solve_b is ``solver_steps`` = 4 Euler steps of the teacher's velocity from s to r; the second
term (CTM's DSM loss, weight lambda = ``dsm_weight`` = 1) is flow matching on the diagonal t = s.
At r = t the target is the teacher's ODE solution itself; at r = s it is the student's own jump.
(Kim et al. call r u; here u is the average velocity.)
sg(theta) is the current weights (no EMA, as in improved consistency training), so the loss is
stateless. Kim et al. compare the two sides after mapping both to data with the stop-gradient
network, solve with Heun steps on a discrete grid and add a GAN term; here the comparison is at
t, and there is no GAN term. Pass a frozen flow network, ``teacher.requires_grad_(False)``, as
``teacher=`` (``toyexp.gcp.train.fit`` forwards it to ``loss``; ``sample`` needs no teacher).
Training time is the flow's plus the map's: 2.3-3.3 times MIP's on the toy tasks at equal steps
(claim S1, ``toyexp/results/README.md``).
Sampling jumps with the learned map: x_{k+1} = X_{k/n,(k+1)/n}(x_k) from x_0 = z, 2 jumps by
default, any n >= 1 valid.

Draw order per call of ``loss``: z (shape of ``act``), the (2, B) time pair, then h (B,).

The authors' public code: ``ctm_loss`` is ours at ``solver_steps=1``, ``dsm_weight=0`` and
h = dt / (t - s) (so r = s + dt), fed s = max(s, t - delta_t) and then t = max(t, s + dt), times
``loss_scale``, divided by dt^2 and by the number of action dimensions (H A on a chunk), as it
averages over batch, horizon and action dims, with dt their ``discrete_dt`` = 0.01 and
``delta_t`` as in ``lmd``. The values agree; their gradient also flows through the target (no
stop-gradient). ``flow_map_sampler`` is ours.

How it differs from MIP: two training stages (a flow, then the map) over a continuum of (s, t);
its optimum is the teacher's ODE map, so 2-jump samples follow a | o (claim S1); MIP regresses
onto a at two fixed noise levels, once. Taxonomy: distributional learning and stochasticity
injection. Not supervised iteration in the paper's sense: a jump's target is the teacher's
integration chained to the student's own jump, not a fixed regression target per step (only
the DSM term on the diagonal is).
"""

import torch

from . import _flowmap
from ._common import AtLeast, action_shape, check_batch, choose, error, initial_noise

NAME = "ctm"
COMPONENTS = {"distributional": True, "stochasticity": True, "supervised_iteration": False}
DEFAULT_NFE = 2
VALID_NFE = AtLeast(1)
NOISE_MODES = ("gaussian", "zero")
DEFAULT_NOISE = "gaussian"
TRAIN_PASSES = 2  # network passes per training step (toyexp.gcp.objectives)
OBS_EXTRA = _flowmap.OBS_EXTRA
TEACHER = "flow"


def solve(teacher, obs: torch.Tensor, x: torch.Tensor, s, r, steps: int) -> torch.Tensor:
    """Euler integration of the teacher's velocity from time ``s`` to ``r`` (both ``(B,)``)."""
    h = (r - s) / steps
    for k in range(steps):
        x = x + _flowmap.column(h, x) * teacher(obs, x, s + k * h)
    return x


def loss(
    net,
    obs: torch.Tensor,
    act: torch.Tensor,
    *,
    teacher=None,
    generator=None,
    norm: str = "l2",
    solver_steps: int = 4,
    dsm_weight: float = 1.0,
) -> torch.Tensor:
    """|| X_{s,t}(I_s) - sg(X_{r,t}(Solve_b(I_s; s -> r))) || + lambda || u(I_s, s, s) - (a - z) ||.

    ``teacher``: a trained flow network ``teacher(obs, x, t)``, required."""
    _flowmap.require_teacher(NAME, teacher)
    check_batch(obs, act)
    z = torch.randn(act.shape, generator=generator, dtype=act.dtype, device=act.device)
    s, t = _flowmap.time_pair(act.shape[0], generator, act)
    r = s + torch.rand(s.shape, generator=generator, dtype=s.dtype, device=s.device) * (t - s)
    s_ = _flowmap.column(s, act)
    x = s_ * act + (1 - s_) * z
    with torch.no_grad():
        target = _flowmap.flow_map(net, obs, solve(teacher, obs, x, s, r, solver_steps), r, t)
    jump = error(_flowmap.flow_map(net, obs, x, s, t), target, norm)
    return jump + dsm_weight * error(_flowmap.velocity(net, obs, x, s, s), act - z, norm)


@torch.no_grad()
def sample(net, obs: torch.Tensor, act_shape, *, nfe=None, noise=None, generator=None):
    """``nfe`` jumps of the learned map from z ~ N(0, I) (or z = 0)."""
    nfe = choose(NAME, "nfe", nfe, DEFAULT_NFE, VALID_NFE)
    noise = choose(NAME, "noise", noise, DEFAULT_NOISE, NOISE_MODES)
    shape = (obs.shape[0], *action_shape(act_shape))
    return _flowmap.integrate(net, obs, initial_noise(noise, shape, generator, obs), nfe)
