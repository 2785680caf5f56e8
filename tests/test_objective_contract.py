"""The objective contract of ``toyexp/gcp/objectives/__init__.py``: a file outside the project that
defines every optional name, and one that defines none of them, each train through ``fit``,
``fit_seeds`` and ``python -m toyexp --objectives <dotted path>``; every optional name is read by
the runner and by Push-T's ``TrainConfig`` from the file, not guessed from the objective's name.
Both files reduce their loss themselves (``.flatten(1).sum(1)``), not through ``_common.error``.
"""

import csv
import importlib
import sys
import textwrap

import pytest
import torch

from minipusht.policies.chunk import FEATURE_DIMS, ChunkPolicy, TrainConfig
from toyexp import runner
from toyexp.__main__ import main
from toyexp.gcp import nets, objectives, train

BARE = '''
    """A throwaway objective with the required names only: regression from a zero input."""

    import torch

    NAME = "bare"
    COMPONENTS = {"distributional": False, "stochasticity": False, "supervised_iteration": False}
    DEFAULT_NFE = 1
    VALID_NFE = (1,)
    NOISE_MODES = ("zero",)
    DEFAULT_NOISE = "zero"


    def _call(net, obs, x, t):
        return net(obs, x, torch.full((obs.shape[0],), t, dtype=obs.dtype, device=obs.device))


    def loss(net, obs, act, *, generator=None, norm="l2"):
        return (_call(net, obs, torch.zeros_like(act), 0.0) - act).square().flatten(1).sum(1)


    @torch.no_grad()
    def sample(net, obs, act_shape, *, nfe=None, noise=None, generator=None):
        shape = (obs.shape[0], *((act_shape,) if isinstance(act_shape, int) else act_shape))
        return _call(net, obs, torch.zeros(shape, dtype=obs.dtype, device=obs.device), 0.0)
'''

FULL = '''
    """A throwaway objective with every optional name: a second pass that refines a frozen
    teacher's answer at a random time, on a network with one extra observation column."""

    import torch

    NAME = "full"
    COMPONENTS = {"distributional": False, "stochasticity": True, "supervised_iteration": True}
    DEFAULT_NFE = 2
    VALID_NFE = (1, 2)
    NOISE_MODES = ("zero",)
    DEFAULT_NOISE = "zero"
    VARIANTS = ("plain", "doubled")
    NAMED_OPTIONS = {"halved": {"scale": 0.5}}
    TRAIN_PASSES = 2
    TIME_SAMPLINGS = ("uniform", "late")
    OBS_EXTRA = 1
    TEACHER = "regression"


    def _call(net, obs, x, t):
        return net(torch.cat([obs, t[:, None]], dim=1), x, t)


    def _time(n, time_sampling, generator, like):
        u = torch.rand(n, generator=generator, dtype=like.dtype, device=like.device)
        return u if time_sampling == "uniform" else 0.5 + 0.5 * u


    def loss(net, obs, act, *, teacher=None, generator=None, norm="l2", variant="plain",
             scale=1.0, time_sampling="uniform"):
        assert variant in VARIANTS and time_sampling in TIME_SAMPLINGS and teacher is not None
        target = scale * act * (2.0 if variant == "doubled" else 1.0)
        zeros = torch.zeros(obs.shape[0], dtype=obs.dtype, device=obs.device)
        with torch.no_grad():
            guess = teacher(obs, torch.zeros_like(act), zeros)
        t = _time(obs.shape[0], time_sampling, generator, obs)
        first = _call(net, obs, torch.zeros_like(act), zeros)
        second = _call(net, obs, guess, t)
        return ((first - target).square() + (second - target).square()).flatten(1).sum(1)


    @torch.no_grad()
    def sample(net, obs, act_shape, *, nfe=None, noise=None, generator=None, variant="plain",
               scale=1.0):
        shape = (obs.shape[0], *((act_shape,) if isinstance(act_shape, int) else act_shape))
        zeros = torch.zeros(obs.shape[0], dtype=obs.dtype, device=obs.device)
        first = _call(net, obs, torch.zeros(shape, dtype=obs.dtype, device=obs.device), zeros)
        return first if nfe == 1 else _call(net, obs, first, zeros + 1.0)
'''


@pytest.fixture
def mylab(tmp_path, monkeypatch):
    """The package ``mylab`` (``mylab.bare``, ``mylab.full``) on ``sys.path``, outside the
    project; its modules and registrations are discarded afterwards."""
    (tmp_path / "mylab").mkdir()
    (tmp_path / "mylab" / "__init__.py").write_text("")
    (tmp_path / "mylab" / "bare.py").write_text(textwrap.dedent(BARE))
    (tmp_path / "mylab" / "full.py").write_text(textwrap.dedent(FULL))
    monkeypatch.syspath_prepend(str(tmp_path))
    monkeypatch.setattr(objectives, "LOADED", {})
    importlib.invalidate_caches()
    yield tmp_path
    for name in [n for n in sys.modules if n == "mylab" or n.startswith("mylab.")]:
        del sys.modules[name]


def _toy(n: int = 64):
    gen = torch.Generator().manual_seed(0)
    obs = 2 * torch.rand(n, 1, generator=gen) - 1
    return obs, torch.sin(3 * obs)


def _net(module, seed: int = 0):
    torch.manual_seed(seed)
    return nets.ConditionalMLP(1 + objectives.declared(module, "OBS_EXTRA"), 1, hidden=16, depth=1)


def test_the_declarations_are_read_from_the_file(mylab):
    full, bare = objectives.get("mylab.full"), objectives.get("mylab.bare")
    assert [objectives.declared(full, n) for n in objectives.OPTIONAL] == [
        ("plain", "doubled"), {"halved": {"scale": 0.5}}, 2, ("uniform", "late"), 1, "regression",
    ]  # fmt: skip
    assert [objectives.declared(bare, n) for n in objectives.OPTIONAL] == list(
        objectives.OPTIONAL.values()
    )
    # The runner: named options and variants as specs, the cost from the passes and the teacher.
    assert runner.parse_spec("mylab.full[halved]").hparams == {"scale": 0.5}
    assert runner.parse_spec("mylab.full[doubled]").hparams == {"variant": "doubled"}
    with pytest.raises(ValueError, match="valid: plain, doubled, halved"):
        runner.parse_spec("mylab.full[tripled]")
    with pytest.raises(ValueError, match="valid: none"):
        runner.parse_spec("mylab.bare[halved]")
    specs = [runner.parse_spec("mylab.full"), runner.parse_spec("mylab.bare")]
    jobs = runner.make_jobs(["reconstruction:report"], specs, seeds=[0, 1], steps=[5], conds=None,
                            losses=["l2"], full=False)  # fmt: skip
    costs = {job.specs[0].name: job.cost for job in jobs}
    assert costs["mylab.full"] == 3 * costs["mylab.bare"]  # two passes and a teacher's one
    assert sorted(len(g) for g in runner.network_groups(jobs)) == [1, 1, 2]  # full distils: alone
    # Push-T: the law of t goes to the objectives that declare one, the extra column to the net.
    config = TrainConfig(objective="mylab.full", time_sampling="late", arch="mlp", variant="plain")
    assert config.loss_kwargs() == {"variant": "plain", "time_sampling": "late"}
    assert TrainConfig(objective="mylab.bare", time_sampling="late").loss_kwargs() == {}
    assert TrainConfig(objective="flow", time_sampling="beta").loss_kwargs() == {
        "time_sampling": "beta"
    }
    width = ChunkPolicy.build_net(config).obs_dim
    assert width == config.n_obs * FEATURE_DIMS[config.obs] + 1


def test_both_files_train_through_fit_and_fit_seeds(mylab):
    data = _toy()
    config = train.OptimConfig(steps=30, batch_size=16, lr=1e-2)
    regression = objectives.get("regression")
    for name in ("mylab.bare", "mylab.full"):
        module = objectives.get(name)
        teacher = {}
        if objectives.declared(module, "TEACHER"):
            flow = nets.ConditionalMLP(1, 1, hidden=16, depth=1)
            train.fit(regression, flow, data, config, seed=0, progress=False)
            teacher = {"teacher": flow.requires_grad_(False)}
        alone = _net(module)
        history = train.fit(module, alone, data, config, seed=0, progress=False, **teacher)
        assert history[-1] < history[0]
        batch = [_net(module, s) for s in (0, 1)]
        stacked = {k: [v, v] for k, v in teacher.items()}
        histories = train.fit_seeds(module, batch, [data, data], config, seeds=[0, 1],
                                    progress=False, **stacked)  # fmt: skip
        assert histories[0] == history and histories[1] != history
        out = module.sample(alone, data[0][:4], 1)
        assert out.shape == (4, 1) and torch.isfinite(out).all()


def test_both_files_run_from_the_toy_command_line(mylab, capsys):
    """``python -m toyexp --objectives mylab.bare mylab.full[halved]``: seeds batched for the
    one, the teacher trained for the other, a row per seed and read-out."""
    out = mylab / "out"
    main(["--task", "reconstruction:report", "--objectives", "mylab.bare", "mylab.full[halved]",
          "mylab.full@1", "--seeds", "0", "1", "--steps", "5", "--jobs", "1", "--quiet",
          "--out", str(out)])  # fmt: skip
    capsys.readouterr()
    with next(out.glob("*runs*.csv")).open() as f:
        rows = list(csv.DictReader(f))
    seen = {(r["objective"], r["seed"]) for r in rows}
    labels = ("mylab.bare", "mylab.full[halved]", "mylab.full@1")
    assert seen == {(label, seed) for label in labels for seed in ("0", "1")}
    assert all(float(r["l2"]) == float(r["l2"]) for r in rows)  # finite, not NaN


def test_a_bad_declaration_is_named_when_the_file_loads(mylab):
    (mylab / "mylab" / "broken.py").write_text(
        textwrap.dedent(BARE).replace('NAME = "bare"', 'NAME = "broken"\nTRAIN_PASSES = 0')
    )
    importlib.invalidate_caches()
    with pytest.raises(ValueError, match="TRAIN_PASSES must be an integer >= 1"):
        objectives.get("mylab.broken")
    (mylab / "mylab" / "partial.py").write_text(
        textwrap.dedent(BARE).replace('DEFAULT_NOISE = "zero"', "")
    )
    importlib.invalidate_caches()
    with pytest.raises(ValueError, match="it lacks DEFAULT_NOISE"):
        objectives.get("mylab.partial")


def test_teacher_kwargs_is_the_one_way_a_distilling_objective_gets_its_teacher():
    """CTM declares flow its teacher: the caller's ``train_teacher`` is asked for that objective
    and its network comes back frozen, with its seconds; regression declares none and the caller
    is never asked (both the toy runner and Push-T's training call this)."""
    asked = []

    def train_teacher(name):
        asked.append(name)
        return torch.nn.Linear(2, 2), 3

    extra, seconds = objectives.teacher_kwargs("ctm", train_teacher)
    assert asked == ["flow"] and seconds == 3.0 and isinstance(seconds, float)
    assert not any(p.requires_grad for p in extra["teacher"].parameters())
    assert objectives.teacher_kwargs("regression", train_teacher) == ({}, 0.0)
    assert asked == ["flow"]
