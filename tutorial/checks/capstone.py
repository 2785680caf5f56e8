"""Checks for the capstone of ``tutorial/01_objectives.ipynb``: an objective of your own.

The student writes one file, ``toyexp/gcp/objectives/<name>.py``, with ``NAME``, ``COMPONENTS``,
``DEFAULT_NFE``, ``loss`` and ``sample`` (the interface of ``toyexp/gcp/objectives/__init__.py``).
``check_capstone(name)`` loads it *by name* (``objectives.get``; a dotted module path also works)
and grades what the library's consumers rely on:

* it is the student's own: not a library objective by name (``"mip"``), by module path
  (``toyexp.gcp.objectives.mip``) or by identity (a ``loss`` or ``sample`` that is, names,
  imports or calls a library objective's; ``toyexp.gcp.objectives._common``'s helpers are allowed);
* the interface: the flags are booleans, ``DEFAULT_NFE`` is one of ``VALID_NFE``, the docstring
  states the method;
* ``loss``: differentiable per-sample losses ``(B,)`` for single actions and for chunks
  ``(B, H, A)`` (the trainer averages them), every random
  draw from ``generator`` (same generator state, same loss, whatever the global seed);
* ``sample``: ``(B, *act_shape)`` for every ``nfe`` and noise mode it declares, reproducible
  from ``generator`` alike;
* feeding: on data with the constant action a = 6, every network call of ``sample`` gets
  inputs whose mean is that of the inputs ``loss`` trained it on at that time (a pass fed ``a``
  instead of ``t* a`` fails);
* the toy CLI: ``python -m toyexp --objectives <name>`` parses it and trains one small network
  on a toy task (run in-process here, without writing files);
* learning: ``toyexp.gcp.train.fit(name, ...)`` on the unimodal toy (a = sin(2 o) + noise), read out
  with ``sample``, recovers E[a | o] within ``TOL``, as every objective of the course does.

``describe(name)`` then trains it on the bimodal toy (the notebook's budget, 1000 steps) and sorts
it into the notebook's three behaviours by the notebook's measurements: *sampling* (the output
varies over draws and under 30% of it lies between the modes; "wrong weights" when the fraction
near +1 is off p(o) by more than 0.1), *mode-snapping* (beyond 0.7 on the majority side at
o = +-0.6), *mean-seeking* (within 0.15 of E[a | o], mostly between the modes). It grades
nothing: the student compares it with the prediction they wrote down.
"""

import types

import torch

from toyexp import population, runner
from toyexp.gcp import nets, objectives, train

from . import guard

#: max |mean of the samples - sin(2 o)| allowed on the unimodal toy's grid
TOL = 0.15
GRID = (-0.6, -0.3, 0.0, 0.3, 0.6)
SLOPE = 0.7  # the bimodal toy: E[a | o] = 0.7 o, p(a = +1 | o) = (1 + 0.7 o) / 2


def refuse_library(name: str, module: types.ModuleType) -> None:
    """``AssertionError`` if the objective is the library's: by name, by module path, or by
    identity (a file whose ``loss`` or ``sample`` is, names or imports a library objective's)."""
    library = {m.__name__: n for n, m in objectives.OBJECTIVES.items()}
    assert name not in objectives.OBJECTIVES and module.__name__ not in library, (
        f"{name!r} is the library's objective {library.get(module.__name__, name)!r}: the "
        "capstone is an objective of your own, in a file of your own"
    )
    against = guard.library_objectives()
    for attr in ("loss", "sample"):
        refs = guard.reaches(getattr(module, attr), against)
        assert not refs, (
            f"{name}.{attr} is the library's ({'; '.join(refs)}): write your own {attr} (the "
            "helpers of toyexp.gcp.objectives._common are fine)"
        )


def load(name) -> types.ModuleType:
    """The objective called ``name``, or ``NotImplementedError`` for the unset stub (None)."""
    if name is None:
        raise NotImplementedError
    if not isinstance(name, str):
        raise AssertionError(f"give the objective's name as a string, got {name!r}")
    try:
        module = objectives.get(name)
    except ValueError as exc:
        where = f"toyexp/gcp/objectives/{name}.py" if "." not in name else name
        raise AssertionError(
            f"objectives.get({name!r}) fails: {exc}. Create {where} with NAME = "
            f"{name.rsplit('.', 1)[-1]!r} (or give the dotted path of a module elsewhere)"
        ) from None
    refuse_library(name, module)
    return module


def _valid_nfe(module) -> list[int]:
    valid = getattr(module, "VALID_NFE", None)
    if valid is None:
        return [module.DEFAULT_NFE]
    if isinstance(valid, (tuple, list, set, frozenset, range)):
        return sorted(valid)
    return [module.DEFAULT_NFE, module.DEFAULT_NFE + 1]  # an open set such as AtLeast(1)


def check_interface(module) -> None:
    flags = module.COMPONENTS
    assert all(isinstance(v, bool) for v in flags.values()), (
        f"COMPONENTS must map each component to True or False, got {flags}"
    )
    valid = getattr(module, "VALID_NFE", None)
    assert valid is None or module.DEFAULT_NFE in valid, (
        f"DEFAULT_NFE = {module.DEFAULT_NFE!r} is not one of VALID_NFE = {valid!r}"
    )
    modes = getattr(module, "NOISE_MODES", None)
    default = getattr(module, "DEFAULT_NOISE", None)
    assert modes is None or default is None or default in modes, (
        f"DEFAULT_NOISE = {default!r} is not one of NOISE_MODES = {modes!r}"
    )
    doc = (module.__doc__ or "").strip()
    assert len(doc) >= 100, (
        "start the file with a docstring that states the loss and the inference rule (as every "
        "file in toyexp/gcp/objectives/ does) and the behaviour you predict on the bimodal toy"
    )


def _setup(seed: int, act_shape):
    gen = torch.Generator().manual_seed(seed)
    torch.manual_seed(seed)
    net = nets.ConditionalMLP(2, act_shape, hidden=16, depth=1)
    return net, torch.randn(8, 2, generator=gen), torch.randn(8, *act_shape, generator=gen)


def check_loss(module) -> None:
    for seed, shape in ((0, (3,)), (1, (4, 2))):
        net, obs, act = _setup(seed, shape)
        values = []
        for global_seed in (123, 456):  # the same generator state under two global RNG states
            torch.manual_seed(global_seed)
            values.append(
                module.loss(net, obs, act, generator=torch.Generator().manual_seed(7), norm="l2")
            )
        value = values[0]
        assert torch.is_tensor(value) and tuple(value.shape) == (obs.shape[0],), (
            f"loss must return the per-sample losses, shape ({obs.shape[0]},) (act shape "
            f"{shape}), got {tuple(getattr(value, 'shape', ())) or type(value)}: sum the error "
            "over the action dimensions, not over the batch (toyexp.gcp.objectives._common.error)"
        )
        value = value.mean()
        assert torch.isfinite(value), f"loss is not finite for act shape {shape}"
        assert torch.equal(values[0].mean(), values[1].mean()), (
            "the loss changed with the global random state: draw every random number from "
            "`generator` (e.g. torch.randn(act.shape, generator=generator)), so that fit's seed "
            "fixes the run"
        )
        assert value.requires_grad, "the loss must be differentiable in the network's weights"
        net.zero_grad()
        value.backward()
        grads = [p.grad.abs().sum() for p in net.parameters() if p.grad is not None]
        assert grads and sum(grads) > 0, "the loss gives the network no gradient"


def check_sample(module) -> None:
    modes = getattr(module, "NOISE_MODES", None) or [None]
    for seed, act_shape, shape in ((0, 3, (3,)), (1, (4, 2), (4, 2))):
        net, obs, _ = _setup(seed, shape)
        for nfe in _valid_nfe(module):
            for noise in modes:
                outs = []
                for global_seed in (123, 456):
                    torch.manual_seed(global_seed)
                    outs.append(module.sample(
                        net, obs, act_shape, nfe=nfe, noise=noise,
                        generator=torch.Generator().manual_seed(7),
                    ))  # fmt: skip
                got = outs[0]
                want = (obs.shape[0], *shape)
                assert tuple(got.shape) == want, (
                    f"sample(..., act_shape={act_shape!r}, nfe={nfe}, noise={noise!r}) returned "
                    f"shape {tuple(got.shape)}, expected {want}"
                )
                assert torch.equal(outs[0], outs[1]), (
                    f"sample (nfe={nfe}, noise={noise!r}) changed with the global random state: "
                    "draw every random number from `generator`"
                )


class _Spy(torch.nn.Module):
    """``net`` that records every input ``(x, t)`` it is called with while ``recording``."""

    def __init__(self, net):
        super().__init__()
        self.net, self.recording, self.calls = net, False, []

    def forward(self, obs, x, t):
        if self.recording:
            t_ = torch.as_tensor(t, dtype=x.dtype).expand(x.shape[0]).detach()
            self.calls.append((x.detach().flatten(1), t_))
        return self.net(obs, x, t)


#: the constant action of ``check_feeding``: large, so that a pass fed a instead of t a is far
#: from everything it was trained on
CONSTANT = 6.0


def check_feeding(name: str, module, steps: int = 400) -> None:
    """Each network call of ``sample`` must be fed what ``loss`` trained it on at that time: on
    data with the constant action a = 6, every input x the sampler gives the trained network at
    time t has, on average, the mean of the inputs the loss gave it at times within 0.05 of t
    (within twice their spread, plus 0.05)."""
    gen = torch.Generator().manual_seed(0)
    obs = 2 * torch.rand(2048, 1, generator=gen) - 1
    act = torch.full_like(obs, CONSTANT)
    spy = _Spy(_trained(name, (obs, act), steps))
    spy.recording = True
    with torch.no_grad():
        for seed in range(4):
            module.loss(spy, obs, act, generator=torch.Generator().manual_seed(seed))
        trained = spy.calls
        spy.calls = []
        module.sample(spy, obs[:256], 1, generator=torch.Generator().manual_seed(1))
    x_train, t_train = (torch.cat(parts) for parts in zip(*trained, strict=True))
    for x, t in spy.calls:
        for t_value in t.unique():
            near = (t_train - t_value).abs() <= 0.05
            assert near.any(), (
                f"sample calls the network at t = {t_value:.3g}, a time the loss never trains"
            )
            mean, spread = x_train[near].mean(0), x_train[near].std(0) + 0.05
            fed = x[t == t_value]
            assert ((fed.mean(0) - mean).abs() <= 2 * spread).all(), (
                f"with a = {CONSTANT:g} everywhere, the loss trains the network at t = "
                f"{t_value:.3g} on inputs of mean {mean.mean():.2f} (spread {spread.mean():.2f}), "
                f"but the sampler feeds it inputs of mean {fed.mean():.2f}: feed each pass what "
                "it was trained on (e.g. t a, not a)"
            )


def check_cli(name: str) -> None:
    """What ``python -m toyexp --task reconstruction:report --objectives <name> --steps 100``
    does for one seed: parse the spec, train one network, evaluate its read-out."""
    try:
        spec = runner.parse_spec(name)
    except ValueError as exc:
        raise AssertionError(f"python -m toyexp --objectives {name} rejects it: {exc}") from None
    jobs = runner.make_jobs(
        ["reconstruction:report"], [spec], seeds=[0], steps=[100], conds=None, losses=["l2"],
        full=False,
    )  # fmt: skip
    row = runner.run_job(jobs[0])["rows"][0]
    assert row["objective"] == name and torch.isfinite(torch.tensor(row["l2"])), (
        f"the toy runner trained {name} but its read-out is not finite: {row}"
    )


def _trained(name: str, data, steps: int, seed: int = 0):
    torch.manual_seed(seed)
    net = nets.ConditionalMLP(1, 1, hidden=64, depth=2)
    config = train.OptimConfig(steps=steps, batch_size=256, lr=2e-3)
    train.fit(name, net, data, config, seed=seed, progress=False)
    return net


def _draws(module, net, n: int = 500) -> torch.Tensor:
    """(len(GRID), n) default read-outs at each grid observation."""
    o = torch.tensor(GRID)[:, None].repeat_interleave(n, 0)
    out = module.sample(net, o, 1, generator=torch.Generator().manual_seed(1))
    return out.detach().view(len(GRID), n)


def check_capstone(name, steps: int = 800) -> None:
    """Load the objective called ``name`` and grade it (see the module docstring)."""
    module = load(name)
    check_interface(module)
    against = guard.library_objectives()
    with guard.watching(against) as hits:
        check_loss(module)
        check_sample(module)
    assert not hits, f"{name} calls the library's objectives ({', '.join(dict.fromkeys(hits))})"
    check_feeding(name, module)
    check_cli(name)
    data = population.unimodal_data(2048, torch.Generator().manual_seed(0))
    draws = _draws(module, _trained(name, data, steps))
    err = (draws.mean(dim=1) - torch.sin(2 * torch.tensor(GRID))).abs().max().item()
    print(f"{name}: {steps} steps on the unimodal toy, max |mean sample - E[a|o]| = {err:.3f}")
    assert err < TOL, (
        f"on unimodal data every objective of the course returns E[a | o] = sin(2 o); yours is "
        f"{err:.3f} away (tolerance {TOL}). Check the loss's targets and that the sampler feeds "
        "each pass what it was trained on"
    )


def describe(name, steps: int = 1000) -> dict:
    """Train ``name`` on the bimodal toy and measure it as the notebook measures the ten (a
    library objective too: this grades nothing)."""
    module = objectives.OBJECTIVES[name] if name in objectives.OBJECTIVES else load(name)
    data = population.bimodal_data(2048, torch.Generator().manual_seed(0))
    a = _draws(module, _trained(name, data, steps))
    o = torch.tensor(GRID)
    p_plus = (1 + SLOPE * o) / 2
    out = {
        "mean_err": (a.mean(dim=1) - SLOPE * o).abs().max().item(),
        "snap": min(a[-1].mean().item(), -a[0].mean().item()),
        "between": (a.abs() < 0.5).float().mean().item(),
        "weights_err": ((a > 0).float().mean(dim=1) - p_plus).abs().max().item(),
        "spread": a.std(dim=1).max().item(),
    }
    if out["spread"] > 1e-4 and out["between"] < 0.3:
        out["group"] = "sampling" + (" (wrong weights)" if out["weights_err"] > 0.1 else "")
    elif out["snap"] > 0.7 and out["between"] < 0.5:
        out["group"] = "mode-snapping"
    elif out["mean_err"] < 0.15 and out["between"] > 0.5:
        out["group"] = "mean-seeking"
    else:
        out["group"] = "none of the three"
    print(
        f"{name} on the bimodal toy: max |mean a - E[a|o]| {out['mean_err']:.2f}, mean a at "
        f"o = +-0.6 on the majority side {out['snap']:+.2f}, fraction |a| < 0.5 "
        f"{out['between']:.2f}, mode weights off p(o) by {out['weights_err']:.2f}, spread over "
        f"draws {out['spread']:.3f}: {out['group']}"
    )
    return out
