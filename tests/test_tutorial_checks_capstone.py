"""The capstone check of notebook 01 accepts the reference answer (``tutorial/solutions/mip3.py``)
and the library's objectives, and rejects objective files with the typical mistakes."""

import importlib
import uuid
from pathlib import Path

import pytest

from toyexp.gcp import objectives
from tutorial.checks import capstone, run

REFERENCE = Path(__file__).resolve().parents[1] / "tutorial" / "solutions" / "mip3.py"


@pytest.fixture
def write_objective(tmp_path, monkeypatch):
    """``write_objective(name, edits)``: the reference file with ``(old, new)`` text edits (or a
    function of its text), as a
    module of a fresh package on ``sys.path``; returns its dotted path."""
    package = tmp_path / f"capstone_{uuid.uuid4().hex}"
    package.mkdir()
    (package / "__init__.py").write_text("")
    monkeypatch.syspath_prepend(str(tmp_path))
    monkeypatch.setattr(objectives, "LOADED", {})

    def write(name: str, edits=()) -> str:
        text = REFERENCE.read_text()
        if callable(edits):
            text = edits(text)
        for old, new in () if callable(edits) else edits:
            assert old in text, old
            text = text.replace(old, new)
        (package / f"{name}.py").write_text(text)
        importlib.invalidate_caches()
        return f"{package.name}.{name}"

    return write


def test_the_reference_passes(capsys):
    assert run(capstone.check_capstone, "tutorial.solutions.mip3")
    assert "check_capstone: passed." in capsys.readouterr().out


def test_the_librarys_objectives_are_refused_by_name_path_and_identity(write_objective):
    for name in ("mip", "regression", "toyexp.gcp.objectives.mip"):
        with pytest.raises(AssertionError, match="is the library's objective"):
            capstone.check_capstone(name)

    def re_export(text):  # the reference's docstring over MIP's own functions
        doc = text[: text.index("import torch")]
        imports = (
            "from toyexp.gcp.objectives.mip import (COMPONENTS, DEFAULT_NFE, DEFAULT_NOISE, "
            "NOISE_MODES, VALID_NFE, loss, sample)\n"
        )
        return doc + imports + "NAME = 'reexport'\n"

    with pytest.raises(
        AssertionError, match="loss is the library's .*toyexp.gcp.objectives.mip.loss"
    ):
        capstone.check_capstone(write_objective("reexport", re_export))

    def delegates(text):  # its own file, but the loss calls MIP's
        return text.replace(
            "    check_batch(obs, act)\n",
            "    from toyexp.gcp.objectives import mip\n\n"
            "    return mip.loss(net, obs, act, generator=generator, norm=norm)\n",
        )

    with pytest.raises(AssertionError, match="imports"):
        capstone.check_capstone(write_objective("delegates", delegates))


def test_a_sampler_that_feeds_a_instead_of_t_a_is_rejected(write_objective):
    edit = ("        a = at_time(net, obs, t * a, t)\n", "        a = at_time(net, obs, a, t)\n")
    with pytest.raises(AssertionError, match="feed each pass what it was trained on"):
        capstone.check_capstone(write_objective("fed_a", [edit]), steps=50)


def test_unset_stub_is_not_attempted(capsys):
    assert not run(capstone.check_capstone, None)
    assert "not attempted" in capsys.readouterr().out


@pytest.mark.slow
def test_describe_sorts_into_the_notebooks_groups():
    assert capstone.describe("tutorial.solutions.mip3")["group"] == "mode-snapping"
    assert capstone.describe("flow")["group"] == "sampling"
    assert capstone.describe("regression")["group"] == "mean-seeking"


def test_unknown_name_names_the_file_to_create():
    with pytest.raises(AssertionError, match="toyexp/gcp/objectives/no_such_objective.py"):
        capstone.check_capstone("no_such_objective")


@pytest.mark.parametrize(
    "edits, message",
    [
        (
            [('"distributional": False', '"distributional": "no"')],
            "True or False",
        ),
        ([("DEFAULT_NFE = 3", "DEFAULT_NFE = 4")], "DEFAULT_NFE"),
        (lambda text: text[text.index("import torch") :], "docstring"),
        (
            [("torch.randn(act.shape, generator=generator,", "torch.randn(act.shape,")],
            "global random state",
        ),
        ([("    return total\n", "    return total.detach()\n")], "differentiable"),
        ([("    return a\n", "    return a[:, :1]\n")], "shape"),
    ],
    ids=["flags", "nfe", "docstring", "global-rng", "detached", "shape"],
)
def test_interface_mistakes_are_rejected(write_objective, edits, message):
    name = write_objective("broken", edits)
    with pytest.raises(AssertionError, match=message):
        capstone.check_capstone(name, steps=50)


def test_an_objective_that_learns_the_wrong_target_is_rejected(write_objective):
    check = "    check_batch(obs, act)\n"
    edit = (check, check + "    act = -act  # every pass regresses -a\n")
    name = write_objective("negated", [edit])
    with pytest.raises(AssertionError, match="returns E\\[a \\| o\\]"):
        capstone.check_capstone(name, steps=200)


def test_a_capstone_objective_trains_on_push_t_by_name(tiny_demos, capsys):
    """The README's path, on Push-T: ``python -m minipusht train --objective <dotted path>`` with
    a tiny U-Net (4 steps, 8 channels, 2 demonstrations), then ``load_policy`` and ``evaluate`` by
    the same name. The plumbing is checked, not the score."""
    import torch

    from minipusht import evaluate, load_policy
    from minipusht.__main__ import main

    torch.set_num_threads(1)
    demos = str(tiny_demos)
    tiny = {"hidden": 8, "depth": 1, "steps": 4, "batch_size": 32}
    argv = ["train", "--objective", "tutorial.solutions.mip3", "--data", demos, "--quiet"]
    main(argv + [f"--{k.replace('_', '-')}={v}" for k, v in tiny.items()])
    assert "tutorial.solutions.mip3 seed 0" in capsys.readouterr().out
    policy = load_policy("tutorial.solutions.mip3", dataset=demos, **tiny)
    assert policy.config.objective == "tutorial.solutions.mip3"
    result = evaluate(policy, 1, max_steps=4, progress=False)
    assert result["steps"][0] == 4 and 0 <= result["score"] <= 1


def test_a_capstone_objective_joins_the_population_figure_by_name(tmp_path, monkeypatch):
    """``python -m toyexp.population --objectives <dotted path>`` at a tiny budget: the
    reference answer is measured beside regression, flow and MIP; a bad name exits 2."""
    from toyexp import population

    tiny = population.Config(n_train=64, steps=5, n_samples=20)
    monkeypatch.setattr(population, "Config", lambda: tiny)
    population.main(["--objectives", "tutorial.solutions.mip3", "--out", str(tmp_path)])
    rows = (tmp_path / "population_custom.csv").read_text().splitlines()
    assert [r.split(",")[0] for r in rows[1:]] == [
        "regression", "flow", "mip", "tutorial.solutions.mip3",
    ]  # fmt: skip
    assert (tmp_path / "population_custom.png").exists()
    with pytest.raises(SystemExit) as exc:
        population.main(["--objectives", "no_such_objective", "--out", str(tmp_path)])
    assert exc.value.code == 2
