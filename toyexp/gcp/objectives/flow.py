"""Flow matching, the generative control policy (paper Eq. ``eq:flow`` and ``eq:ode``).

    b_theta = argmin_theta  E || b_t(I_t | o) - dI_t/dt ||^2,
              t ~ Unif[0, 1],  z ~ N(0, I),  I_t = t a + (1 - t) z,  dI_t/dt = a - z

The network predicts a *velocity*. Sampling integrates d a_t / dt = b_t(a_t | o) from a_0 = z with
``nfe`` Euler steps of size h = 1/nfe (appendix "Integrated Flow Prediction"):
a_{k+1} = a_k + h b_{hk}(a_k | o); the paper's default is 9 steps. Noise modes for z: "gaussian"
(a sample of the learned distribution, the paper's default), "zero" (z = 0, a deterministic
policy) and "mean" (the average over ``n_samples`` = 64 integrated draws, the paper's "mean
action" of Table B). With z ~ N(0, I) and exact integration the samples follow a | o, modes
included (claim T3).

``time_sampling`` chooses the law of t in training: ``"uniform"`` (the paper's), ``"logit_normal"``
(t = sigmoid(n), n ~ N(0, 1), more weight on the middle of the path, as in rectified-flow image
models) or ``"beta"`` (t = 0.999 (1 - u), u ~ Beta(1.5, 1), more weight on the noisy end, as in
pi0's action expert); an option for the Push-T recipe search, not part of the paper's method.

The L1 option replaces the squared error with the absolute error; it has no flow-matching
derivation (the paper's toy appendix says as much) and is offered for the loss ablation only.

Draw order per call of ``loss``: z (shape of ``act``), then t's draw (shape (B,)).

The authors' public code: ``flow_loss`` is ours times ``loss_scale``, divided by H on a chunk
(their norm sums the last axis only, ``_common``); ``ode_sampler`` is ours, its ``sample_mode``
"stochastic" our "gaussian" and "zero" our "zero" (their ``optimization_default.yaml`` sets
"zero"; their Push-T evaluation runs 9, 3 and 1 steps).

Taxonomy: distributional learning, stochasticity injection, supervised iteration (an independent
regression target for every t).
"""

import torch

from ._common import AtLeast, action_shape, at_time, check_batch, choose, error, initial_noise

NAME = "flow"
COMPONENTS = {"distributional": True, "stochasticity": True, "supervised_iteration": True}
DEFAULT_NFE = 9
VALID_NFE = AtLeast(1)
NOISE_MODES = ("gaussian", "zero", "mean")
DEFAULT_NOISE = "gaussian"
TIME_SAMPLINGS = ("uniform", "logit_normal", "beta")


def sample_time(n: int, time_sampling: str, generator, like: torch.Tensor) -> torch.Tensor:
    """(n,) training times in [0, 1] drawn by ``time_sampling`` (see the module docstring)."""
    kw = {"generator": generator, "dtype": like.dtype, "device": like.device}
    if time_sampling == "uniform":
        return torch.rand(n, **kw)
    if time_sampling == "logit_normal":
        return torch.sigmoid(torch.randn(n, **kw))
    if time_sampling == "beta":  # Beta(1.5, 1) by its inverse CDF, u = U^(1 / 1.5)
        return 0.999 * (1 - torch.rand(n, **kw) ** (1 / 1.5))
    raise ValueError(f"flow: unknown time_sampling {time_sampling!r}; valid: {TIME_SAMPLINGS}")


def loss(
    net,
    obs: torch.Tensor,
    act: torch.Tensor,
    *,
    generator=None,
    norm: str = "l2",
    time_sampling: str = "uniform",
) -> torch.Tensor:
    """|| b(o, I_t, t) - (a - z) || with t ~ U[0, 1] (or ``time_sampling``), z ~ N(0, I)."""
    check_batch(obs, act)
    z = torch.randn(act.shape, generator=generator, dtype=act.dtype, device=act.device)
    t = sample_time(act.shape[0], time_sampling, generator, act)
    t_ = t.view(-1, *([1] * (act.dim() - 1)))
    interpolant = t_ * act + (1 - t_) * z
    return error(net(obs, interpolant, t), act - z, norm)


def integrate(net, obs: torch.Tensor, z: torch.Tensor, nfe: int) -> torch.Tensor:
    """Euler integration of the learned field from ``a_0 = z`` over [0, 1] in ``nfe`` steps."""
    a, h = z, 1.0 / nfe
    for k in range(nfe):
        a = a + h * at_time(net, obs, a, k * h)
    return a


@torch.no_grad()
def sample(
    net,
    obs: torch.Tensor,
    act_shape,
    *,
    nfe=None,
    noise=None,
    generator=None,
    n_samples: int = 64,
):
    """Integrate from z (zero, one Gaussian draw, or the mean over ``n_samples`` draws)."""
    nfe = choose(NAME, "nfe", nfe, DEFAULT_NFE, VALID_NFE)
    noise = choose(NAME, "noise", noise, DEFAULT_NOISE, NOISE_MODES)
    shape = (obs.shape[0], *action_shape(act_shape))
    if noise != "mean":
        return integrate(net, obs, initial_noise(noise, shape, generator, obs), nfe)
    # The mean action: integrate n_samples draws per observation in one batch, then average.
    repeated = obs.repeat_interleave(n_samples, dim=0)
    z = torch.randn(
        (shape[0] * n_samples, *shape[1:]), generator=generator, dtype=obs.dtype, device=obs.device
    )
    return integrate(net, repeated, z, nfe).view(shape[0], n_samples, *shape[1:]).mean(dim=1)
