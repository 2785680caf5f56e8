"""The flow map shared by the few-step shortcut objectives ``ctm``, ``lmd`` and ``meanflow``.

Times as in ``flow``: t = 0 is noise, t = 1 data, I_t = t a + (1 - t) z. The flow map X_{s,t}
sends a point at time s of flow's ODE to where the ODE takes it at time t (here s <= t):

    X_{s,t}(x) = x + (t - s) u(o, x, s, t),     so X_{s,s} = identity,

with u the average velocity over [s, t]; on the diagonal u(o, x, s, s) = b_s(x | o), flow's
velocity. A shortcut policy learns X (or u) for every pair (s, t) and samples by jumping.

Two times, one network. The shared protocol ``net(obs, x, t)`` has a single time slot, so the map
packs the gap t - s into the observation and puts one of the two times in the slot:

    u(o, x, s, t) = net([o, t - s], x, s)      (``slot="s"``, the default: ctm, lmd)
    u(o, x, s, t) = net([o, t - s], x, t)      (``slot="t"``: meanflow)

Any shared-protocol network built for ``obs_dim + OBS_EXTRA`` observation columns serves
(``OBS_EXTRA = 1``; e.g. ``ConditionalMLP(obs_dim + 1, act_shape)``); at t = s it is a flow
velocity network with one extra input held at 0. Callers of ``loss`` and ``sample`` pass the
plain observation; only the network's construction changes, and every parameter stays in the
caller's network (``toyexp.gcp.train.fit`` optimises it as any other). The slot holds the time that
an objective's Jacobian-vector product keeps fixed (LMD differentiates in t, MeanFlow in s), so
the derivative passes through the raw gap column and not through ``ConditionalMLP``'s sinusoidal
time features, whose frequencies reach 128 cycles per unit time. With the derivative through
those features, on the bimodal toy (1000 steps, lr 2e-3), MeanFlow's loss, whose target holds
the derivative, and LMD's ended far above their losses through the gap column.

Sampling with n = ``nfe`` jumps on the grid t_k = k / n from x_0 = z:
x_{k+1} = X_{t_k, t_{k+1}}(x_k) = x_k + (1/n) u(o, x_k, t_k, t_{k+1}). One jump is one network
call; as n grows the rule becomes flow's Euler integration of the diagonal.
"""

import torch

OBS_EXTRA = 1


def column(t: torch.Tensor, like: torch.Tensor) -> torch.Tensor:
    """``t (B,)`` viewed as ``(B, 1, ...)`` to broadcast against ``like (B, *act_shape)``."""
    return t.view(-1, *([1] * (like.dim() - 1)))


def velocity(net, obs, x: torch.Tensor, s: torch.Tensor, t: torch.Tensor, slot: str = "s"):
    """u(o, x, s, t) = net([o, t - s], x, s), or net([o, t - s], x, t) for ``slot="t"``."""
    return net(torch.cat([obs, (t - s)[:, None]], dim=1), x, s if slot == "s" else t)


def flow_map(net, obs, x: torch.Tensor, s: torch.Tensor, t: torch.Tensor, slot: str = "s"):
    """X_{s,t}(x) = x + (t - s) u(o, x, s, t)."""
    return x + column(t - s, x) * velocity(net, obs, x, s, t, slot)


def time_pair(n: int, generator, like: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
    """(s, t), each ``(n,)``: the smaller and larger of a ``(2, n)`` uniform draw, i.e. uniform on
    the triangle 0 <= s <= t <= 1."""
    pair = torch.rand((2, n), generator=generator, dtype=like.dtype, device=like.device)
    return pair.min(dim=0).values, pair.max(dim=0).values


def times(n: int, value: float, like: torch.Tensor) -> torch.Tensor:
    """A ``(n,)`` tensor of ``value`` with ``like``'s dtype and device."""
    return torch.full((n,), float(value), dtype=like.dtype, device=like.device)


def integrate(net, obs: torch.Tensor, z: torch.Tensor, nfe: int, slot: str = "s"):
    """``nfe`` jumps of the learned map from x_0 = ``z`` along the grid k / nfe."""
    x, n = z, obs.shape[0]
    for k in range(nfe):
        x = flow_map(net, obs, x, times(n, k / nfe, obs), times(n, (k + 1) / nfe, obs), slot)
    return x


def require_teacher(name: str, teacher) -> None:
    """``ValueError`` saying how to get a teacher unless one was passed."""
    if teacher is None:
        raise ValueError(
            f"{name} distils a trained flow: pass teacher=<flow network net(obs, x, t)>, e.g. "
            f"trained by toyexp.gcp.train.fit('flow', ...) and frozen with .requires_grad_(False)"
        )
