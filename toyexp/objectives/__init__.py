"""Every objective of the paper, one module each, behind one interface.

Each module defines ``NAME``, ``COMPONENTS`` (the paper's three components: distributional
learning, stochasticity injection, supervised iterative computation), ``DEFAULT_NFE``,
``VALID_NFE``, ``NOISE_MODES``, ``DEFAULT_NOISE`` and

    loss(net, obs, act, *, generator=None, norm="l2", **hparams) -> scalar tensor
    sample(net, obs, act_shape, *, nfe=None, noise=None, generator=None, **hparams)
        -> (B, *act_shape)

with the network protocol ``net(obs (B, obs_dim), x (B, *act_shape), t (B,)) -> (B, *act_shape)``.
The two-pass objectives' ``sample`` also takes ``perturb=None``, a callable applied to the first
pass's output before anything uses it (the perturbed-first-pass study, claim A4).
Hyper-parameters are keyword arguments with the paper's defaults (``t_star=0.9``; ``obs_noise``
defaults to 1 - t_star; ``variant=`` where the paper gives two versions).

    from toyexp import objectives
    mip = objectives.get("mip")
"""

from types import ModuleType

from . import (
    flow,
    mip,
    mip_dagger,
    mip_dagger_obs,
    mip_nosup,
    mip_obs,
    regression,
    residual_regression,
    straight_flow,
    tsd,
)

OBJECTIVES: dict[str, ModuleType] = {
    module.NAME: module
    for module in (
        regression,
        flow,
        straight_flow,
        residual_regression,
        tsd,
        mip,
        mip_dagger,
        mip_nosup,
        mip_obs,
        mip_dagger_obs,
    )
}


def get(name: str | ModuleType) -> ModuleType:
    """The objective module called ``name`` (a module is returned as is)."""
    if isinstance(name, ModuleType):
        return name
    if name not in OBJECTIVES:
        raise ValueError(f"unknown objective {name!r}; valid: {', '.join(OBJECTIVES)}")
    return OBJECTIVES[name]
