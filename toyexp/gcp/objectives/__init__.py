"""Every objective of the paper, one module each, behind one interface.

An objective is one file. Its contract is what that file defines; nothing else in the project
guesses a fact about an objective from its name. ``_load`` checks every name below.

Required:

- ``NAME``: its name (the file name, for a file of this folder).
- ``COMPONENTS``: the paper's three components, ``{"distributional": bool, "stochasticity":
  bool, "supervised_iteration": bool}``.
- ``DEFAULT_NFE``, ``VALID_NFE`` (a tuple, or ``_common.AtLeast(n)``): function evaluations at
  inference, the default one of the valid ones.
- ``NOISE_MODES``, ``DEFAULT_NOISE``: the sampler's noise modes (e.g. ``"zero"``,
  ``"gaussian"``) and the default one of them.
- ``loss(net, obs, act, *, generator=None, norm="l2", **hparams) -> (B,)``: the per-sample
  losses (``_common.error`` sums the error over every action dimension); the trainer averages
  them (``toyexp.gcp.train.fit``: over the batch; ``fit_seeds``: per seed). Every random draw takes
  ``generator``.
- ``sample(net, obs, act_shape, *, nfe=None, noise=None, generator=None, **hparams)
  -> (B, *act_shape)``.

Optional (the default when absent in brackets):

- ``VARIANTS``: the values of the ``variant=`` keyword its ``loss`` and ``sample`` take
  (``tsd[appendix]``) [none].
- ``NAMED_OPTIONS``: ``{label: keyword arguments}`` of ``loss`` and ``sample`` that a spec can
  name like a variant (``straight_flow[toy_code]`` = ``interpolant_input=True``) [none].
- ``TRAIN_PASSES``: network passes of one training step, its relative cost [1].
- ``TIME_SAMPLINGS``: the laws of t its ``loss`` takes as ``time_sampling=``, the first the
  default (flow's; Push-T's ``TrainConfig.time_sampling`` is passed only to these) [none].
- ``OBS_EXTRA``: observation columns its network needs beyond the task's (the shortcut
  objectives pack a second time there, ``_flowmap``) [0].
- ``TEACHER``: the objective whose trained network ``loss`` distils, passed as ``teacher=``
  (frozen), always through ``teacher_kwargs`` [none].

with the network protocol ``net(obs (B, obs_dim), x (B, *act_shape), t (B,)) -> (B, *act_shape)``.
The two-pass objectives' ``sample`` also takes ``perturb=None``, a callable applied to the first
pass's output before anything uses it (the perturbed-first-pass study, claim A4).
Hyper-parameters are keyword arguments with the paper's defaults (``t_star=0.9``; ``obs_noise``
defaults to 1 - t_star; ``variant=`` where the paper gives two versions).

    from toyexp.gcp import objectives
    mip = objectives.get("mip")

``OBJECTIVES`` holds the paper's ten. Any other name is looked up as a module: ``get("ctm")``
imports ``toyexp.gcp.objectives.ctm``, ``get("mylab.my_objective")`` that dotted path, and registers
it in ``LOADED`` once it passes the checks above. So one new file in this folder (copy one,
change ``NAME`` to its file name) is an objective that ``toyexp.gcp.train.fit``, ``python -m toyexp
--objectives`` and ``python -m minipusht train --objective`` accept by name. ``SHORTCUTS`` are
the few-step flow-map objectives of this folder (claim S1).
"""

import importlib
import pkgutil
from collections.abc import Callable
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
REQUIRED = ("NAME", "COMPONENTS", "DEFAULT_NFE", "VALID_NFE", "NOISE_MODES", "DEFAULT_NOISE",
            "loss", "sample")  # fmt: skip
# The optional declarations and the value an objective without one has.
OPTIONAL = {"VARIANTS": (), "NAMED_OPTIONS": {}, "TRAIN_PASSES": 1, "TIME_SAMPLINGS": (),
            "OBS_EXTRA": 0, "TEACHER": None}  # fmt: skip
COMPONENT_KEYS = ("distributional", "stochasticity", "supervised_iteration")
LOADED: dict[str, ModuleType] = {}


def names() -> list[str]:
    """Every name ``get`` can resolve without a dotted path: the paper's objectives, those loaded
    since, and the other public modules of this folder (and of any folder on ``__path__``)."""
    found = [info.name for info in pkgutil.iter_modules(__path__) if not info.name.startswith("_")]
    return list(dict.fromkeys([*OBJECTIVES, *sorted({*LOADED, *found})]))


def _load(name: str) -> ModuleType:
    """Import ``toyexp.gcp.objectives.<name>`` (or the dotted path ``name``) and check it."""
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
    problems = _problems(module)
    if problems:
        raise ValueError(f"{path} is not a valid objective: {'; '.join(problems)}")
    return module


def _strings(value) -> bool:
    return isinstance(value, tuple) and all(isinstance(v, str) for v in value)


def _problems(module: ModuleType) -> list[str]:
    """What is wrong with the declarations of the objective ``module`` (empty: nothing)."""
    out = []
    if not isinstance(module.COMPONENTS, dict) or set(module.COMPONENTS) != set(COMPONENT_KEYS):
        out.append(f"COMPONENTS must have the keys {', '.join(COMPONENT_KEYS)}")
    if module.DEFAULT_NFE not in module.VALID_NFE:
        out.append(f"DEFAULT_NFE {module.DEFAULT_NFE!r} is not in VALID_NFE")
    if not _strings(module.NOISE_MODES) or module.DEFAULT_NOISE not in module.NOISE_MODES:
        out.append("NOISE_MODES must be a tuple of names holding DEFAULT_NOISE")
    if not callable(module.loss) or not callable(module.sample):
        out.append("loss and sample must be functions")
    if not _strings(declared(module, "VARIANTS")):
        out.append("VARIANTS must be a tuple of names")
    named = declared(module, "NAMED_OPTIONS")
    if not (isinstance(named, dict) and all(isinstance(v, dict) for v in named.values())):
        out.append("NAMED_OPTIONS must map a label to a dict of keyword arguments")
    passes = declared(module, "TRAIN_PASSES")
    if not (isinstance(passes, int) and passes >= 1):
        out.append("TRAIN_PASSES must be an integer >= 1")
    if not _strings(declared(module, "TIME_SAMPLINGS")):
        out.append("TIME_SAMPLINGS must be a tuple of names")
    extra = declared(module, "OBS_EXTRA")
    if not (isinstance(extra, int) and extra >= 0):
        out.append("OBS_EXTRA must be an integer >= 0")
    teacher = declared(module, "TEACHER")
    if teacher is not None and not (isinstance(teacher, str) and teacher != module.NAME):
        out.append("TEACHER must be the name of another objective")
    return out


def declared(module: ModuleType, name: str):
    """The objective ``module``'s declaration ``name`` (one of ``OPTIONAL``), or its default."""
    return getattr(module, name, OPTIONAL[name])


def teacher_kwargs(name: str, train_teacher: Callable[[str], tuple]) -> tuple[dict, float]:
    """How a distilling objective gets its teacher, the one way for every caller.

    For the objective ``name`` that declares ``TEACHER``, ``train_teacher(TEACHER)`` returns
    ``(network, seconds)``: the caller trains it with the student's data, seed and budget, or
    takes it from where it keeps trained networks (Push-T: the checkpoint cache; the toy runner,
    whose networks train in seconds and are not cached on disk: the ones trained in its
    process). The network is frozen and handed to ``loss`` as ``{"teacher": network}``, with
    its training seconds (a distilled policy's training time is end to end). Any other
    objective: ``({}, 0.0)``, and ``train_teacher`` is not called.
    """
    teacher_name = declared(get(name), "TEACHER")
    if teacher_name is None:
        return {}, 0.0
    network, seconds = train_teacher(teacher_name)
    return {"teacher": network.requires_grad_(False)}, float(seconds)


def get(name: str | ModuleType) -> ModuleType:
    """The objective module called ``name`` (a module is returned as is).

    Unknown names are imported as ``toyexp.gcp.objectives.<name>`` or as a dotted module path and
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
