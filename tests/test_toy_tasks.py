"""The toy tasks' data and metrics on inputs with known answers, and the runner end to end.

Metric tests build predictions whose score is known in closed form (the truth, its negative,
vectors orthogonal to the relevant subspace) so each metric is checked against its definition.
"""

import csv
import math
import subprocess
import sys
from pathlib import Path

import pytest
import torch

from toyexp import tasks
from toyexp.__main__ import main
from toyexp.gcp import objectives
from toyexp.runner import SHORTCUT_OBJECTIVES, make_jobs, parse_spec
from toyexp.tables import summarize
from toyexp.tasks import lie, projection, reconstruction, sin_inverse
from toyexp.tasks._common import l1_l2, residual_ratio, trig_sum

ROOT = Path(__file__).resolve().parents[1]
ALL_CONFIGS = [(name, c) for name, m in tasks.TASKS.items() for c in m.CONFIGS]


def data_of(task, config):
    module = tasks.get(task)
    return module.make_data(0, module.CONFIGS[config])


@pytest.mark.parametrize(("task", "config"), ALL_CONFIGS)
def test_data_is_deterministic_and_shaped(task, config):
    a, b = data_of(task, config), data_of(task, config)
    for name in ("train_obs", "train_act", "eval_obs", "eval_act"):
        assert torch.equal(getattr(a, name), getattr(b, name)), name
    assert a.train_obs.shape[1] == 1 and a.train_act.shape[0] == a.train_obs.shape[0]
    assert a.eval_act.shape[1:] == a.train_act.shape[1:]
    assert torch.isfinite(a.eval_act).all()


@pytest.mark.parametrize(("task", "config"), ALL_CONFIGS)
def test_truth_scores_perfectly(task, config):
    module, data = tasks.get(task), data_of(task, config)
    metrics = module.evaluate(data.eval_act, data)
    zero_keys = {
        "sin_inverse": ("mse_high", "mse_smooth", "mse_all"),
        "reconstruction": ("l1", "l2"),
        "projection": ("l1", "l2", "boundary", "subspace_pred"),
        "lie": ("l1", "l2", "proj_mean", "proj_max"),
    }[task]
    for key in zero_keys:
        assert metrics[key] == pytest.approx(0.0, abs=1e-6), key
    if task == "lie":
        assert metrics["cos_mean"] == pytest.approx(1.0) and metrics["cos_min"] == pytest.approx(1)


def test_seed_changes_random_parts_only():
    a = projection.make_data(0)
    b = projection.make_data(1)
    assert torch.equal(a.train_obs, b.train_obs)
    assert not torch.allclose(a.info["projectors"], b.info["projectors"])
    assert torch.equal(reconstruction.make_data(0).eval_act, reconstruction.make_data(5).eval_act)


def test_l1_l2_and_trig_sum_on_known_numbers():
    got = l1_l2(torch.tensor([[1.0, -1.0], [3.0, 0.0]]), torch.zeros(2, 2))
    assert got["l1"] == pytest.approx(5 / 4) and got["l2"] == pytest.approx(math.sqrt(11 / 4))
    c = torch.tensor([0.0, 0.5])
    value = trig_sum(c, torch.tensor([2.0, 3.0]), torch.tensor([0.1, 0.2]), torch.tensor([1.0, 2]))
    want = torch.sin(2 * c + 0.1) + 2 * torch.cos(3 * c + 0.2)
    torch.testing.assert_close(value, want)


def test_residual_ratio_is_zero_inside_one_outside_nan_for_zero():
    projector = torch.diag(torch.tensor([1.0, 1.0, 0.0]))
    vectors = torch.tensor([[1.0, 2.0, 0.0], [0.0, 0.0, -3.0], [1.0, 0.0, 1.0], [0.0, 0.0, 0.0]])
    ratio = residual_ratio(vectors, projector)
    torch.testing.assert_close(ratio[:3], torch.tensor([0.0, 1.0, 1 / math.sqrt(2)]).double())
    assert math.isnan(ratio[3])


def test_projection_prediction_orthogonal_to_its_subspace_has_residual_one():
    data = projection.make_data(0)
    gen = torch.Generator().manual_seed(0)
    v = torch.randn(data.eval_act.shape, generator=gen, dtype=torch.float64)
    own = data.info["projectors"][data.info["eval_interval"]]
    outside_own = v - torch.einsum("mij,mj->mi", own, v)
    assert projection.evaluate(outside_own.float(), data)["subspace_pred"] == pytest.approx(1, 1e-5)
    # Orthogonal to the span of the two subspaces meeting at each boundary, inside its window.
    pred = v.clone()
    for window, span in zip(data.info["windows"], data.info["boundary_projectors"], strict=True):
        pred[window] = v[window] - v[window] @ span.T
    metrics = projection.subspace_metrics(pred.float(), data)
    assert metrics["boundary"] == pytest.approx(1.0, abs=1e-5)
    # Error form: an error lying inside the local span scores 0 however large it is.
    inside = data.eval_act.double().clone()
    for window, span in zip(data.info["windows"], data.info["boundary_projectors"], strict=True):
        inside[window] += 5 * (v[window] @ span.T)
    assert projection.subspace_metrics(inside.float(), data)["diag_err"] == pytest.approx(
        0, abs=1e-5
    )


def test_projection_report_config_is_beyond_nyquist():
    data = projection.make_data(0, projection.CONFIGS["report"])
    freqs = data.info["freqs"]
    assert freqs.numel() == 64 and int((freqs > projection.nyquist(50)).sum()) == 46
    assert projection.first_primes(6) == [2, 3, 5, 7, 11, 13]
    resolvable = projection.make_data(0).info["freqs"]
    assert resolvable.max() < projection.nyquist(50) / 10


def test_lie_cosine_and_projection_on_known_predictions():
    data = lie.make_data(0)
    axes = data.info["axes"].float()
    perpendicular = torch.stack([-axes[..., 1], axes[..., 0]], dim=-1)
    metrics = lie.evaluate(perpendicular, data)
    assert metrics["proj_mean"] == pytest.approx(1.0) and metrics["proj_max"] == pytest.approx(1)
    assert metrics["cos_mean"] == pytest.approx(0.0, abs=1e-6)
    flipped = lie.evaluate(-data.eval_act, data)
    assert flipped["cos_mean"] == pytest.approx(-1.0) and flipped["proj_mean"] == pytest.approx(
        0, abs=1e-6
    )
    # The report's unsigned-axis cosine gives the truth only the mean sign of the weights.
    truth = lie.evaluate(data.eval_act, data)
    assert truth["cos_axis"] == pytest.approx(data.info["weights"].sign().mean().item(), abs=1e-6)
    assert abs(truth["cos_axis"]) < 0.1


def test_sin_inverse_bands_lipschitz_and_std():
    data = sin_inverse.make_data(0)
    assert data.train_obs.abs().min() >= 1e-4 and len(data.train_obs) == 1024
    line = 3 * data.eval_obs
    metrics = sin_inverse.evaluate(line, data, std=torch.full_like(line, 0.25))
    assert metrics["lipschitz"] == pytest.approx(3.0, rel=1e-4)
    assert metrics["std_high"] == pytest.approx(0.25) and metrics["std_smooth"] == pytest.approx(
        0.25
    )
    assert math.isnan(sin_inverse.evaluate(line, data)["std_high"])
    x = data.eval_obs[:, 0].abs()
    want = ((line - data.eval_act)[x < 0.1] ** 2).mean().item()
    assert metrics["mse_high"] == pytest.approx(want, rel=1e-5)
    y = data.eval_act
    mask = torch.ones(len(y), dtype=torch.bool)
    assert sin_inverse.relative_distance(line, line, y, mask) == 0.0
    rows = sin_inverse.compare({0: {"flow@9:zero": line, "regression": line}}, data)
    assert rows[0]["pair"] == "flow@9:zero vs regression" and rows[0]["rel_all"] == 0.0


def test_spec_parsing_and_network_sharing():
    spec = parse_spec("tsd[appendix]@1:zero")
    assert (spec.name, spec.variant, spec.nfe, spec.noise) == ("tsd", "appendix", 1, "zero")
    assert spec.hparams == {"variant": "appendix"}
    assert parse_spec("straight_flow[toy_code]@9").hparams == {"interpolant_input": True}
    assert parse_spec("mip@1").net_key == parse_spec("mip").net_key
    for bad, message in [
        ("diffusion", "valid: regression"),
        ("mip@3", "invalid nfe"),
        ("regression:gaussian", "invalid noise"),
        ("mip[paper]", "unknown variant"),
        ("flow@9@1", "bad objective spec"),
    ]:
        with pytest.raises(ValueError, match=message):
            parse_spec(bad)
    specs = [parse_spec(s) for s in ("mip", "mip@1", "regression")]
    jobs = make_jobs(
        ["reconstruction"],
        specs,
        seeds=[0, 1],
        steps=[None],
        conds=["film"],
        losses=["l2"],
        full=False,
    )
    assert len(jobs) == 4 and {len(job.specs) for job in jobs} == {1, 2}
    # The shortcut objectives are specs like any other (loaded by name), any number of jumps.
    assert parse_spec("ctm@1:zero").noise == "zero" and parse_spec("meanflow@5").nfe == 5
    with pytest.raises(ValueError, match="invalid noise"):
        parse_spec("lmd:uniform")


def test_cli_shortcuts_counts_the_teacher_in_the_training_time(tmp_path, capsys):
    """S1: a distilled policy's training time is its teacher flow's plus its own; the teacher is
    the flow row's network (trained once, the same seconds)."""
    argv = "--shortcuts --task reconstruction --seeds 0 --steps 3 --jobs 1 --quiet"
    main([*argv.split(), "--out", str(tmp_path)])
    out = capsys.readouterr().out
    assert "training time in s, end to end" in out
    with (tmp_path / "shortcuts.csv").open() as f:
        rows = {row["objective"]: row for row in csv.DictReader(f)}
    assert list(rows) == list(SHORTCUT_OBJECTIVES)
    flow_s = float(rows["flow@9"]["train_s_mean"])
    for name in ("ctm", "lmd"):
        assert float(rows[name]["teacher_s_mean"]) == flow_s
        assert float(rows[name]["train_s_mean"]) > flow_s
    assert float(rows["meanflow"]["teacher_s_mean"]) == 0.0
    assert rows["ctm:zero"]["train_s_mean"] == rows["ctm"]["train_s_mean"]  # one network
    assert float(rows["mip"]["time_vs_mip"]) == 1.0


def test_summary_mean_and_std():
    rows = [
        {
            "task": "t",
            "config": "c",
            "objective": "o",
            "cond": "film",
            "loss": "l2",
            "steps": 1,
            "seed": s,
            "l2": v,
        }
        for s, v in enumerate([1.0, 2.0, 3.0])
    ]
    (summary,) = summarize(rows)
    assert summary["n"] == 3 and summary["l2_mean"] == 2.0 and summary["l2_std"] == 1.0


def test_toy_code_straight_flow_option_matches_its_equation():
    """interpolant_input=True: || pi(o, t a + (1 - t) z, 0) - a ||, sampled feeding a_s."""

    class Probe(torch.nn.Module):
        def __init__(self):
            super().__init__()
            self.w = torch.nn.Parameter(torch.tensor([0.5, -1.0]))
            self.b = torch.nn.Parameter(torch.tensor([0.1, 0.2]))

        def forward(self, obs, x, t):
            return self.w * x + obs.sum(1, keepdim=True) + self.b + t[:, None]

    module, net = objectives.get("straight_flow"), Probe()
    gen = torch.Generator().manual_seed(0)
    obs, act = torch.randn(5, 3, generator=gen), torch.randn(5, 2, generator=gen)
    got = module.loss(
        net, obs, act, generator=torch.Generator().manual_seed(4), interpolant_input=True
    )
    replay = torch.Generator().manual_seed(4)
    z = torch.randn(act.shape, generator=replay)
    t = torch.rand(5, generator=replay)[:, None]
    want = (net(obs, t * act + (1 - t) * z, torch.zeros(5)) - act).square().sum(1)  # (B,)
    torch.testing.assert_close(got, want)
    a = torch.zeros(5, 2)
    for k in range(3):
        s, t = k / 3, (k + 1) / 3
        a = (t - s) / (1 - s) * net(obs, a, torch.zeros(5)) + (1 - t) / (1 - s) * a
    out = module.sample(net, obs, 2, nfe=3, noise="zero", interpolant_input=True)
    torch.testing.assert_close(out, a)
    assert not torch.allclose(out, module.sample(net, obs, 2, nfe=3, noise="zero"))


@pytest.mark.slow
def test_cli_end_to_end_writes_tables_and_figures(tmp_path, capsys):
    main(
        [
            "--task",
            "sin_inverse",
            "reconstruction",
            "--objectives",
            "regression",
            "flow@9:zero",
            "flow@9:mean",
            "mip@1",
            "--seeds",
            "0",
            "1",
            "--steps",
            "3",
            "--out",
            str(tmp_path),
            "--quiet",
        ]
    )
    out = capsys.readouterr().out
    assert "== sin_inverse [paper]" in out and "== reconstruction [report]" in out
    assert "flow@9:zero vs regression" in out and "total wall time" in out
    for name in ("sin_inverse-paper", "reconstruction-report"):
        assert (tmp_path / f"{name}.png").stat().st_size > 0
        runs = (tmp_path / f"{name}_runs.csv").read_text().splitlines()
        assert len(runs) == 1 + 4 * 2  # header + 4 read-outs x 2 seeds
    assert (tmp_path / "sin_inverse-paper_pairs.csv").exists()
    summary = (tmp_path / "reconstruction-report_summary.csv").read_text()
    assert "ref:truth" in summary and "mip@1" in summary


def test_cli_steps_sweep_writes_the_sweep_figure(tmp_path):
    main(
        [
            "--task",
            "lie:resolvable",
            "--objectives",
            "regression",
            "--seeds",
            "0",
            "--steps",
            "2",
            "4",
            "--out",
            str(tmp_path),
            "--quiet",
        ]
    )
    assert (tmp_path / "lie-resolvable_steps.png").stat().st_size > 0


@pytest.mark.parametrize(
    ("argv", "message"),
    [
        (["--task", "nope"], "unknown task"),
        (["--task", "projection:wide"], "unknown config"),
        (["--objectives", "flow@0"], "invalid nfe"),
        (["--cond", "attention"], "invalid choice"),
        (["--seeds", "-1"], "argument --seeds: expected an integer >= 0, got '-1'"),
        (["--steps", "0"], "argument --steps: expected an integer >= 1, got '0'"),
        (["--jobs", "0"], "argument --jobs: expected an integer >= 1, got '0'"),
        (["--device", "tpu"], "device 'tpu' is not available here; valid: cpu"),
    ],
)
def test_bad_arguments_exit_2_with_one_line_error(argv, message, capsys):
    with pytest.raises(SystemExit) as exit_info:
        main(argv)
    assert exit_info.value.code == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert message in err[-1] and err[-1].startswith("python -m toyexp: error:")


def test_bad_argument_exit_code_through_the_module_entry_point():
    done = subprocess.run(
        [sys.executable, "-m", "toyexp", "--objectives", "diffusion"],
        cwd=ROOT,
        capture_output=True,
        text=True,
        timeout=120,
    )
    assert done.returncode == 2 and "valid: regression, flow" in done.stderr


def test_the_module_entry_point_trains_in_two_worker_processes(tmp_path):
    """``python -m toyexp`` with two jobs sends each group to a spawned worker, which imports
    the function it runs by module name: one defined in the package's ``__main__`` (which a
    worker cannot import) breaks the process pool. Two seeds trained alone make two groups."""
    argv = ["--task", "sin_inverse", "--objectives", "regression", "--seeds", "0", "1"]
    argv += ["--steps", "3", "--sequential", "--jobs", "2", "--quiet", "--out", str(tmp_path)]
    done = subprocess.run([sys.executable, "-m", "toyexp", *argv], cwd=ROOT,
                          capture_output=True, text=True, timeout=300)  # fmt: skip
    assert done.returncode == 0, done.stderr[-2000:]
    assert (tmp_path / "sin_inverse-paper_runs.csv").is_file()


@pytest.mark.parametrize("name", list(tasks.TASKS))
def test_every_task_declares_every_name_of_the_spec(name):
    """The interface ``toyexp/tasks/__init__.py`` lists, ``compare`` included (None where a
    task has no curves to compare): the report reads the declaration, it does not probe."""
    module = tasks.get(name)
    for attr in ("NAME", "CONFIGS", "OBJECTIVES", "TABLE_METRICS", "KEY_METRICS", "make_data",
                 "evaluate", "describe", "plot", "compare"):  # fmt: skip
        assert hasattr(module, attr), f"{name} does not declare {attr}"
    assert module.compare is None or callable(module.compare)
    assert (module.compare is None) == (name != "sin_inverse")  # the one task with pairs
