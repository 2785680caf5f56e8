"""MIP with three passes: the reference answer to the capstone of ``01_objectives.ipynb``.

    loss = || pi(o, 0, 0) - a ||^2 + || pi(o, I_t1, t1) - a ||^2 + || pi(o, I_t2, t2) - a ||^2,
           I_t = t a + (1 - t) z,   z ~ N(0, I) (one draw for both noisy passes),
           (t1, t2) = (0.5, 0.9)

    inference:  a0 = pi(o, 0, 0),   a1 = pi(o, t1 a0, t1),   a = pi(o, t2 a1, t2)

MIP (``toyexp/gcp/objectives/mip.py``) with one more supervised denoising pass in between. Every
pass regresses the clean action: the first from a zero input (regression, optimum E[a | o]), the
others from the action noised to t1 and t2. At inference each noisy pass is handed t times the
previous pass's output, with z = 0, as in MIP. ``nfe`` = 1, 2 or 3 stops after that many passes
(2 is MIP's read-out with the second pass trained at t1 instead of t* = 0.9).

Prediction on the bimodal toy (a = +-1): the last pass sees t2 a1 with a1 already pushed
towards the majority mode, so the policy snaps to a mode, deterministically, as MIP does.

Copied to ``toyexp/gcp/objectives/mip3.py`` this file is the objective ``"mip3"``; from here it
loads as ``objectives.get("tutorial.solutions.mip3")``. It imports the shared helpers by their
absolute path so that it works from either place.

Draw order per call of ``loss``: z (shape of ``act``).

Taxonomy: stochasticity injection and supervised iteration, no distributional learning.
"""

import torch

from toyexp.gcp.objectives._common import action_shape, at_time, check_batch, choose, error

NAME = "mip3"
COMPONENTS = {"distributional": False, "stochasticity": True, "supervised_iteration": True}
DEFAULT_NFE = 3
VALID_NFE = (1, 2, 3)
NOISE_MODES = ("zero",)
DEFAULT_NOISE = "zero"
TRAIN_PASSES = 3  # network passes per training step (toyexp.gcp.objectives)
TIMES = (0.5, 0.9)


def loss(
    net,
    obs: torch.Tensor,
    act: torch.Tensor,
    *,
    generator=None,
    norm: str = "l2",
    times: tuple[float, float] = TIMES,
) -> torch.Tensor:
    """|| pi(o, 0, 0) - a || + sum over t in ``times`` of || pi(o, t a + (1 - t) z, t) - a ||."""
    check_batch(obs, act)
    z = torch.randn(act.shape, generator=generator, dtype=act.dtype, device=act.device)
    total = error(at_time(net, obs, torch.zeros_like(act), 0.0), act, norm)
    for t in times:
        total = total + error(at_time(net, obs, t * act + (1 - t) * z, t), act, norm)
    return total


@torch.no_grad()
def sample(
    net,
    obs: torch.Tensor,
    act_shape,
    *,
    nfe=None,
    noise=None,
    generator=None,
    times: tuple[float, float] = TIMES,
) -> torch.Tensor:
    """a0 = pi(o, 0, 0), then a = pi(o, t a, t) for the first ``nfe - 1`` of ``times``."""
    nfe = choose(NAME, "nfe", nfe, DEFAULT_NFE, VALID_NFE)
    choose(NAME, "noise", noise, DEFAULT_NOISE, NOISE_MODES)
    zeros = torch.zeros(
        (obs.shape[0], *action_shape(act_shape)), dtype=obs.dtype, device=obs.device
    )
    a = at_time(net, obs, zeros, 0.0)
    for t in times[: nfe - 1]:
        a = at_time(net, obs, t * a, t)
    return a
