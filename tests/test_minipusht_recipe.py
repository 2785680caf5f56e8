"""The training recipe's machinery: config <-> cache key, learning curves, the public policy API,
the temporal U-Net's network protocol, the EMA warm-up."""

import copy
from dataclasses import asdict, fields, replace

import numpy as np
import pytest
import torch

import minipusht
from minipusht import data, report
from minipusht.policies import evaluation, training
from minipusht.policies.chunk import FIRST_FIELDS, ChunkPolicy, TrainConfig
from minipusht.studies import recipe
from toyexp.gcp import loop, nets, objectives, train

plain_evaluate = evaluation.evaluate

# Every field the recipe added, away from its default.
RECIPE_CONFIG = TrainConfig(
    objective="flow",
    hidden=8,
    depth=1,
    steps=12,
    batch_size=32,
    ema=0.9,
    ema_warmup=True,
    lr_schedule="linear",
    warmup=0.25,
    lr_final=0.1,
    weight_decay=1e-4,
    grad_clip=1.0,
    time_sampling="beta",
    obs="block",
    action_frame="relative",
)


def test_recipe_config_round_trips_through_the_checkpoint_cache(tiny_demos, monkeypatch):
    calls, laws = [], []
    flow = objectives.get("flow")
    sample_time = flow.sample_time
    monkeypatch.setattr(flow, "sample_time", lambda n, law, *a: laws.append(law) or
                        sample_time(n, law, *a))  # fmt: skip

    def curve(policy, point):
        calls.append(policy)
        return {"probe": float(len(calls)), "seen_step": point["step"]}

    policy, meta = training.train(RECIPE_CONFIG, tiny_demos, 0, progress=False, curve=curve,
                            curve_points=3)  # fmt: skip
    assert policy.config == RECIPE_CONFIG
    assert set(laws) == {"beta"} and len(laws) == RECIPE_CONFIG.steps  # the config's law of t
    sha = data.load(tiny_demos).sha256
    assert meta["key"] == training.cache_key(RECIPE_CONFIG, sha, 0)
    assert training.find_checkpoint(RECIPE_CONFIG, sha, 0) == training.CACHE_DIR / (
        training.checkpoint_name(RECIPE_CONFIG, meta["key"])
    )
    # Every recipe field is part of the key: changing any one of them misses the cache.
    defaults = asdict(TrainConfig())
    added = [f.name for f in fields(TrainConfig) if f.name not in FIRST_FIELDS]
    for name in (n for n in added if getattr(RECIPE_CONFIG, n) != defaults[n]):
        changed = replace(RECIPE_CONFIG, **{name: defaults[name]})
        assert training.cache_key(changed, sha, 0) != meta["key"], name
    # A default-valued added field stays out of the key (older checkpoints keep their names).
    assert training.cache_key(TrainConfig(), sha, 0) == training.cache_key(
        replace(TrainConfig(), time_sampling="uniform"), sha, 0
    )
    # The learning curve: 12 steps, 3 points -> steps 4, 8, 12, stored in the checkpoint.
    assert [p["step"] for p in meta["curve"]] == [4, 8, 12]
    assert [p["probe"] for p in meta["curve"]] == [1.0, 2.0, 3.0]
    assert [p["seen_step"] for p in meta["curve"]] == [4, 8, 12]
    assert all(p["train_seconds"] >= 0 for p in meta["curve"])
    # The last measured policy is the final (EMA) network, as stored.
    for a, b in zip(calls[-1].net.parameters(), policy.net.parameters(), strict=True):
        torch.testing.assert_close(a, b)


def test_load_policy_and_evaluate_public_api(tiny_demos):
    config = TrainConfig(objective="regression", hidden=8, depth=1, steps=5, batch_size=32)
    with pytest.raises(FileNotFoundError, match="python -m minipusht train --objective regression"):
        minipusht.load_policy("regression", dataset=str(tiny_demos), hidden=8, depth=1, steps=5,
                              batch_size=32)  # fmt: skip
    trained, _ = training.train(config, tiny_demos, 0, progress=False)
    loaded = minipusht.load_policy(
        "regression", dataset=str(tiny_demos), hidden=8, depth=1, steps=5, batch_size=32
    )
    for a, b in zip(trained.net.parameters(), loaded.net.parameters(), strict=True):
        torch.testing.assert_close(a, b)
    with pytest.raises(TypeError, match="unknown TrainConfig field 'widht'"):
        minipusht.load_policy("regression", widht=3)
    result = minipusht.evaluate(loaded, episodes=2, reset_seeds=[5, 6], max_steps=16,
                                progress=False)  # fmt: skip
    assert {"score", "success", "steps"} <= set(result)
    np.testing.assert_array_equal(result["steps"], [16, 16])


def test_load_policy_finds_every_shipped_checkpoint():
    from minipusht.policies import zoo

    paths = sorted(training.SHIPPED_DIR.glob("*.pt"))
    assert paths, "no shipped checkpoints"
    shipped_data = [training.DEFAULT_DATA, *zoo.QUALITY_DATA.values()]
    by_sha = {data.load(name).sha256: name for name in shipped_data}
    defaults = asdict(TrainConfig())
    for path in paths:
        policy, meta = training.load_checkpoint(path)
        assert meta["dataset_sha256"] in by_sha, f"{path.name}: trained on data that is not shipped"
        config = asdict(policy.config)
        overrides = {k: v for k, v in config.items() if v != defaults[k] and k != "objective"}
        dataset = by_sha[meta["dataset_sha256"]]
        found = minipusht.load_policy(policy.config.objective, meta["seed"], dataset=dataset,
                                      **overrides)  # fmt: skip
        for a, b in zip(found.net.parameters(), policy.net.parameters(), strict=True):
            torch.testing.assert_close(a, b)


def test_recipe_runs_cover_every_knob_and_reject_unknown_ones():
    all_runs = recipe.runs()
    assert {r["knob"] for r in all_runs} == set(recipe.KNOBS)
    assert all(r["config"].objective == r["objective"] for r in all_runs)
    flow_only = {r["objective"] for r in all_runs if r["knob"] == "time_sampling"}
    assert flow_only == {"flow"}
    with pytest.raises(ValueError, match="valid: base"):
        recipe.runs(["width"])
    only = recipe.runs(["ema"], settings=["0.995 with warm-up"])
    assert {r["setting"] for r in only} == {"0.995 with warm-up"}
    with pytest.raises(ValueError, match="unknown setting 'nope'"):
        recipe.runs(["ema"], settings=["nope"])


def test_recipe_search_writes_curves_point_by_point_and_resumes(tiny_demos, tmp_path, monkeypatch):
    """A tiny search end to end: every curve point in the CSV, the summary files, nothing
    retrained on a second call, and the partial curve of an interrupted run replaced."""
    monkeypatch.setattr(recipe, "BASE", replace(recipe.BASE, hidden=8, depth=1, steps=8))
    monkeypatch.setattr(recipe, "BASE_DATA", str(tiny_demos))
    monkeypatch.setattr(recipe, "EPISODES", 2)
    monkeypatch.setattr(recipe, "NFES", (1,))
    monkeypatch.setattr(
        evaluation, "evaluate", lambda *a, **k: plain_evaluate(*a, **k | {"max_steps": 8})
    )
    out = tmp_path / "search"
    rows = recipe.STUDY(knobs=["base"], objectives=("regression", "flow"), jobs=1, out_dir=out)
    curve = [r for r in rows if r["knob"] == "base"]
    assert [int(r["step"]) for r in curve] == [2, 4, 6, 8] * 2
    assert {r["setting"] for r in rows if r["knob"] == "nfe"} == {"1 Euler steps"}
    assert {"recipe_runs.csv", "recipe.csv", "recipe.png"} <= {p.name for p in out.iterdir()}
    assert (
        recipe.STUDY(knobs=["base"], objectives=("regression", "flow"), jobs=1, out_dir=out) == rows
    )  # resumed: nothing
    # An interrupted run's first points, as a killed process leaves them, are redone whole.
    partial = [r for r in rows if r["objective"] == "regression"][:2]
    report.write_csv(out / "recipe_runs.csv", partial)
    again = recipe.STUDY(knobs=["base"], objectives=("regression",), jobs=1, out_dir=out)
    assert [int(r["step"]) for r in again] == [2, 4, 6, 8]


@pytest.mark.parametrize("name", objectives.OBJECTIVES)
def test_temporal_unet_satisfies_the_network_protocol(name):
    """Shapes, gradients into every parameter, and the same numbers for the same seed."""

    def build_and_step(seed):
        torch.manual_seed(seed)
        net = nets.TemporalUNet(6, (8, 2), hidden=8, depth=2)
        gen = torch.Generator().manual_seed(1)
        obs, act = torch.randn(5, 6, generator=gen), torch.randn(5, 8, 2, generator=gen)
        module = objectives.get(name)
        loss = module.loss(net, obs, act, generator=torch.Generator().manual_seed(2))
        grads = torch.autograd.grad(loss.mean(), list(net.parameters()), allow_unused=True)
        out = module.sample(net, obs, (8, 2), generator=torch.Generator().manual_seed(3))
        return loss, grads, out

    loss, grads, out = build_and_step(0)
    assert out.shape == (5, 8, 2) and torch.isfinite(out).all()
    # Every parameter gets a finite gradient (none is cut off from the output); regression
    # feeds x = 0, so the input convolution's weight is the one that cannot learn.
    assert all(g is not None and torch.isfinite(g).all() for g in grads)
    zero = sum(float(g.abs().sum()) == 0 for g in grads)
    assert zero == (1 if name == "regression" else 0)
    loss2, grads2, out2 = build_and_step(0)
    torch.testing.assert_close(loss, loss2, rtol=0, atol=0)
    torch.testing.assert_close(out, out2, rtol=0, atol=0)
    loss3, _, _ = build_and_step(1)
    assert not torch.equal(loss, loss3)


def test_temporal_unet_output_varies_along_the_horizon_for_a_constant_input():
    """With x = 0 (regression's input) the chunk must still vary in time: the observation map."""
    torch.manual_seed(0)
    net = nets.TemporalUNet(4, (8, 2), hidden=8, depth=1)
    out = net(torch.randn(3, 4), torch.zeros(3, 8, 2), torch.zeros(3))
    assert float(out.detach().std(dim=1).min()) > 1e-3
    with pytest.raises(ValueError, match="divisible"):
        nets.TemporalUNet(4, (6, 2), depth=2)
    # depth 0: no levels, one block over the chunk; a chunk of one action still varies with obs.
    flat = nets.TemporalUNet(4, (1, 2), hidden=8, depth=0)
    obs = torch.randn(3, 4)
    out = flat(obs, torch.zeros(3, 1, 2), torch.zeros(3))
    assert out.shape == (3, 1, 2) and float(out.detach().std(dim=0).min()) > 1e-3
    build = ChunkPolicy.build_net(TrainConfig(arch="unet", hidden=8, depth=2))
    assert isinstance(build, nets.TemporalUNet)


def test_ema_warmup_is_the_hand_computed_running_average():
    """avg_n = d_n avg_{n-1} + (1 - d_n) w_n with d_n = min(0.9, (1 + n) / (10 + n))."""
    torch.manual_seed(0)
    net = nets.ConditionalMLP(2, 3, hidden=8, depth=1)
    obs, act = torch.randn(16, 2), torch.randn(16, 3)
    seen = []
    start = copy.deepcopy(net)
    # Recording the raw weights after each step needs a second, identical, EMA-free run.
    raw = copy.deepcopy(net)
    config = train.OptimConfig(steps=6, batch_size=8, lr=1e-2)
    train.fit("regression", raw, (obs, act), config, seed=4, progress=False,
              callback=lambda s, m: seen.append(copy.deepcopy(m)), callback_every=1)  # fmt: skip
    train.fit("regression", net, (obs, act), replace(config, ema=0.9, ema_warmup=True), seed=4,
              progress=False)  # fmt: skip
    avg = [p.detach().clone() for p in start.parameters()]
    for n, model in enumerate(seen):
        decay = min(0.9, (1 + n) / (10 + n))
        avg = [decay * a + (1 - decay) * p.detach() for a, p in zip(avg, model.parameters(),
                                                                    strict=True)]  # fmt: skip
    for a, p in zip(avg, net.parameters(), strict=True):
        torch.testing.assert_close(p.detach(), a)
    assert loop.ema_decay(0, 0.999, True) == pytest.approx(0.1)
    assert loop.ema_decay(10_000, 0.999, True) == 0.999


def test_the_contenders_are_drawn_against_time(tmp_path):
    """``recipe_time.png`` is written once every contender has a curve point, and not before:
    not with none, not with one of the two."""
    from minipusht.studies import recipe_figures

    point = {"seed": 0, "parameters": 1, "nfe": "", "step": 10, "train_seconds": 60.0,
             "score": 0.5, "success": 0.1, "episode_steps": 300.0, "tflop": 0.1}  # fmt: skip
    base = {"knob": "base", "setting": recipe.KNOBS["base"][0][0], "objective": "regression"}
    recipe_figures.write_summary([base | point], tmp_path)
    assert not (tmp_path / "recipe_time.png").exists()
    (knob0, setting0), (knob1, setting1) = recipe.CONTENDERS
    rows = [base | point, {"knob": knob1, "setting": setting1, "objective": "flow"} | point]
    recipe_figures.write_summary(rows, tmp_path)
    assert not (tmp_path / "recipe_time.png").exists() and (tmp_path / "recipe.png").exists()
    rows.append({"knob": knob0, "setting": setting0, "objective": "mip"} | point)
    recipe_figures.write_summary(rows, tmp_path)
    assert (tmp_path / "recipe_time.png").exists()


def test_the_contenders_of_two_searches_are_drawn_together(tmp_path, monkeypatch):
    """``recipe --time-with``: the two contenders drawn from two folders, each curve labelled
    with its folder; a contender in both is drawn from OUT only; one found in neither is an
    error, not a figure of one curve."""
    from minipusht.studies import recipe_figures

    (k0, s0), (k1, s1) = recipe.CONTENDERS
    point = {"seed": 0, "parameters": 1, "nfe": "", "step": 10, "train_seconds": 60.0,
             "score": 0.5, "success": 0.1, "episode_steps": 300.0, "tflop": 0.1}  # fmt: skip
    out, other = tmp_path / "caps", tmp_path / "bf16"
    for folder, rows in ((out, [(k1, s1, 0.7)]), (other, [(k0, s0, 0.8), (k1, s1, 0.1)])):
        folder.mkdir()
        report.write_csv(folder / "recipe_runs.csv",
                         [{"knob": k, "setting": st, "objective": "mip"} | point | {"score": sc}
                          for k, st, sc in rows])  # fmt: skip
    drawn = {}
    real = recipe_figures.plot_time
    monkeypatch.setattr(recipe_figures, "plot_time",
                        lambda rows, path, source: drawn.update(rows=rows, source=source)
                        or real(rows, path, source))  # fmt: skip
    recipe.STUDY(out_dir=out, time_with=str(other), progress=False)
    assert drawn["source"] == {(k0, s0): "bf16", (k1, s1): "caps"}
    assert sorted(float(r["score"]) for r in drawn["rows"]) == [0.7, 0.8]  # not the 0.1 in both
    assert (out / "recipe_time.png").exists() and not (other / "recipe_time.png").exists()
    assert not (out / "recipe.csv").exists()  # it draws; it does not summarise or train
    (other / "recipe_runs.csv").write_text((other / "recipe_runs.csv").read_text().splitlines()[0])
    with pytest.raises(ValueError, match="no runs of"):
        recipe.STUDY(out_dir=out, time_with=str(other), progress=False)


def test_two_searches_compare_at_the_last_step_both_measured():
    """``recipe --compare``: a run is compared at the last step both searches measured (not at
    either one's last), and each knob's choice is made among its settings and the base that
    both searches finished, with its margin over the runner-up; between the tables, the spread
    of the differences over the runs both finished."""
    from minipusht.studies import recipe_figures

    base = recipe.KNOBS["base"][0][0]

    def point(knob, setting, step, score):
        return {"knob": knob, "setting": setting, "objective": "regression", "seed": 0,
                "step": step, "score": score}  # fmt: skip

    regenerated = [point("base", base, 10000, 0.30), point("base", base, 20000, 0.50),
                   point("size", "64x3", 20000, 0.40), point("size", "256x4", 10000, 0.20),
                   point("size", "256x4", 20000, 0.60)]  # fmt: skip
    committed = [point("base", base, 10000, 0.25), point("base", base, 20000, 0.47),
                 point("size", "64x3", 20000, 0.55),
                 point("size", "256x4", 10000, 0.90)]  # fmt: skip
    text = recipe_figures.compare(regenerated, committed, ("new", "old"))
    assert f"| base | {base} | regression | 20000 | 0.500 | 0.470 | +0.030 |" in text
    # 256x4 reached its last step in the new search only: compared at step 10000 ...
    assert "| size | 256x4 | regression | 10000 of 20000 | 0.200 | 0.900 | -0.700 |" in text
    # ... and, unfinished in one search, not a candidate for the choice.
    assert f"| size | regression | {base} | 0.100 | 64x3 | 0.080 | no |" in text
    # the finished runs' differences, +0.03 (base) and -0.15 (64x3): sd 0.18 / sqrt(2)
    assert (
        "2 runs finished in both: difference mean -0.060, standard deviation 0.127, "
        "median |difference| 0.090, largest -0.150"
    ) in text
    assert "| ema |" not in text  # neither search ran it


def test_the_paper_preset_is_the_authors_recipe_and_flags_override_it():
    from minipusht.__main__ import _train_config, build_parser
    from minipusht.policies.chunk import PRESETS

    args = build_parser().parse_args(["train", "--preset", "paper", "--steps", "7"])
    config = _train_config(args)
    assert {k: getattr(config, k) for k in PRESETS["paper"] if k != "steps"} == {
        k: v for k, v in PRESETS["paper"].items() if k != "steps"
    }
    assert config.steps == 7  # the flag given beside the preset wins
    net = ChunkPolicy.build_net(config)
    assert sum(p.numel() for p in net.parameters()) > 20e6  # the authors' ~20M-parameter MLP
    assert net.blocks[0].fc1.out_features == 4 * 512  # expansion 4
    obs, x, t = torch.zeros(3, net.obs_dim), torch.zeros(3, 16, 2), torch.zeros(3)
    torch.manual_seed(0)
    net.train()
    assert not torch.equal(net(obs, x, t), net(obs, x, t))  # dropout acts in training
    net.eval()
    assert torch.equal(net(obs, x, t), net(obs, x, t))  # and not at inference
    with pytest.raises(ValueError, match="MLP options"):
        ChunkPolicy.build_net(TrainConfig(arch="unet", dropout=0.1))
