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

``OBJECTIVES`` holds the paper's ten. Any other name is looked up as a module: ``get("ctm")``
imports ``toyexp.objectives.ctm``, ``get("mylab.my_objective")`` that dotted path, and registers
it in ``LOADED`` if it defines ``NAME``, ``loss``, ``sample``, ``COMPONENTS`` and ``DEFAULT_NFE``.
So one new file in this folder (copy one, change ``NAME`` to its file name) is an objective that
``toyexp.train.fit`` and ``python -m toyexp --objectives`` accept by name. ``SHORTCUTS`` are the
few-step flow-map objectives of this folder (claim S1); they declare ``OBS_EXTRA`` (observation
columns their network needs beyond the task's, see ``_flowmap``) and, when they distil a trained
network, ``TEACHER`` (the objective that trains it; ``loss`` takes it as ``teacher=``).
"""

import importlib
import pkgutil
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


SHORTCUTS = ("ctm", "lmd", "meanflow")
REQUIRED = ("NAME", "loss", "sample", "COMPONENTS", "DEFAULT_NFE")
COMPONENT_KEYS = ("distributional", "stochasticity", "supervised_iteration")
LOADED: dict[str, ModuleType] = {}


def names() -> list[str]:
    """Every name ``get`` can resolve without a dotted path: the paper's objectives, those loaded
    since, and the other public modules of this folder (and of any folder on ``__path__``)."""
    found = [info.name for info in pkgutil.iter_modules(__path__) if not info.name.startswith("_")]
    return list(dict.fromkeys([*OBJECTIVES, *sorted({*LOADED, *found})]))


def _load(name: str) -> ModuleType:
    """Import ``toyexp.objectives.<name>`` (or the dotted path ``name``) and check it."""
    path = name if "." in name else f"{__name__}.{name}"
    try:
        module = importlib.import_module(path)
    except ModuleNotFoundError as exc:  # only a missing module itself means "unknown name"
        if exc.name is None or not (path == exc.name or path.startswith(exc.name + ".")):
            raise
        raise ValueError(f"unknown objective {name!r}; valid: {', '.join(names())}") from None
    missing = [attr for attr in REQUIRED if not hasattr(module, attr)]
    if missing:
        raise ValueError(f"{path} is not an objective: it lacks {', '.join(missing)}")
    if "." not in name and module.NAME != name:
        raise ValueError(
            f"{path} declares NAME = {module.NAME!r}; it must be its file name {name!r}"
        )
    if set(module.COMPONENTS) != set(COMPONENT_KEYS):
        raise ValueError(f"{path}: COMPONENTS must have the keys {', '.join(COMPONENT_KEYS)}")
    return module


def get(name: str | ModuleType) -> ModuleType:
    """The objective module called ``name`` (a module is returned as is).

    Unknown names are imported as ``toyexp.objectives.<name>`` or as a dotted module path and
    kept in ``LOADED``; ``ValueError`` naming the valid choices if there is no such module.
    """
    if isinstance(name, ModuleType):
        return name
    if name in OBJECTIVES:
        return OBJECTIVES[name]
    if name not in LOADED:
        if not all(part.isidentifier() for part in name.split(".")):
            raise ValueError(f"unknown objective {name!r}; valid: {', '.join(names())}")
        LOADED[name] = _load(name)
    return LOADED[name]


def argument(name: str) -> str:
    """``name`` if ``get`` resolves it, else ``argparse.ArgumentTypeError`` with ``get``'s
    one-line message (valid choices listed): the ``type=`` of every command-line objective."""
    import argparse

    try:
        get(name)
    except ValueError as exc:
        raise argparse.ArgumentTypeError(str(exc)) from None
    return name
