"""Several seeds trained as one batched model (``train.fit_seeds``) end bit for bit where
separate ``fit`` runs end, per seed: one numeric path, whatever the batch of seeds."""

from dataclasses import replace

import pytest
import torch

from toyexp.gcp import batched, nets, objectives, train

SEEDS = [3, 4, 5]
# Every option that touches the update: EMA with warm-up, AdamW, a schedule with warm-up, and
# a clip small enough to act at every step (it is per seed in the batched model).
CONFIG = train.OptimConfig(
    steps=15, batch_size=16, lr=1e-3, ema=0.9, ema_warmup=True, weight_decay=1e-4,
    lr_schedule="cosine", warmup=0.2, grad_clip=0.05,
)  # fmt: skip


def build(name: str, seed: int, act_shape=(3, 2), obs_dim: int = 2) -> nets.ConditionalMLP:
    torch.manual_seed(seed)
    extra = objectives.declared(objectives.get(name), "OBS_EXTRA")
    return nets.ConditionalMLP(obs_dim + extra, act_shape, hidden=16, depth=2)


def datasets(n: int = 40, obs_dim: int = 2, act_shape=(3, 2)):
    gen = torch.Generator().manual_seed(0)
    return [(torch.randn(n, obs_dim, generator=gen), torch.randn(n, *act_shape, generator=gen))
            for _ in SEEDS]  # fmt: skip


def same_bytes(a: torch.nn.Module, b: torch.nn.Module) -> bool:
    """Whether two networks' weights are equal byte for byte."""
    pairs = zip(a.state_dict().values(), b.state_dict().values(), strict=True)
    return all(p.numpy().tobytes() == q.numpy().tobytes() for p, q in pairs)


@pytest.mark.parametrize("name", ["regression", "flow", "mip", "tsd", "mip_obs", "ctm", "meanflow"])
def test_batched_seeds_equal_separate_runs(name):
    data = datasets()
    teachers = None
    if objectives.declared(objectives.get(name), "TEACHER"):
        teachers = [build("flow", 100 + s).requires_grad_(False) for s in SEEDS]
    separate = []
    for k, (d, seed) in enumerate(zip(data, SEEDS, strict=True)):
        net = build(name, seed)
        extra = {"teacher": teachers[k]} if teachers else {}
        separate.append((train.fit(name, net, d, CONFIG, seed=seed, progress=False, **extra), net))
    together = [build(name, s) for s in SEEDS]
    extra = {"teacher": teachers} if teachers else {}
    histories = train.fit_seeds(name, together, data, CONFIG, seeds=SEEDS, progress=False,
                                **extra)  # fmt: skip
    for (history, net), batched_history, batched_net in zip(
        separate, histories, together, strict=True
    ):
        assert batched_history == history
        assert same_bytes(net, batched_net)
    # The seeds really differ: a batched model that shared one seed's noise would not pass above.
    assert histories[0] != histories[1]


@pytest.mark.parametrize("name", ["regression", "mip"])
def test_a_toy_network_alone_and_among_its_seeds_is_bit_identical(name):
    """The toy shapes (1 -> 1: a one-wide output layer, where a batched matmul picks another
    kernel by the number of seeds) and a clip that acts: ``fit``, ``fit_seeds`` with K = 1 and
    seed 0 of ``fit_seeds`` with K = 3 give the same weights, byte for byte, after 40 steps."""
    config = replace(CONFIG, steps=40, batch_size=32, grad_clip=0.5)
    data = datasets(100, obs_dim=1, act_shape=(1,))
    alone = build(name, 0, (1,), 1)
    train.fit(name, alone, data[0], config, seed=0, progress=False)
    one = build(name, 0, (1,), 1)
    train.fit_seeds(name, [one], data[:1], config, seeds=[0], progress=False)
    three = [build(name, s, (1,), 1) for s in (0, 1, 2)]
    train.fit_seeds(name, three, data, config, seeds=[0, 1, 2], progress=False)
    assert same_bytes(alone, one), "fit and fit_seeds (K = 1) differ"
    assert same_bytes(one, three[0]), "seed 0 alone and among 3 seeds differ"


def test_an_objective_whose_loss_is_not_per_sample_is_refused():
    """The contract: ``loss`` returns ``(B,)``; a batch mean is named as the fault."""
    import types

    module = types.ModuleType("scalar")
    module.NAME = "scalar"
    module.loss = lambda net, obs, act, generator=None: (
        objectives.get("regression").loss(net, obs, act).mean()
    )
    data = datasets()[0]
    with pytest.raises(ValueError, match=r"scalar: loss must return the per-sample losses"):
        train.fit(module, build("regression", 0), data, CONFIG, seed=0, progress=False)


def test_a_draw_without_a_batch_dimension_and_unstackable_layers_are_refused():
    gens = [torch.Generator().manual_seed(s) for s in SEEDS]
    placeholder = torch.Generator()
    with batched.SeedDraws(placeholder, gens, 4), pytest.raises(NotImplementedError, match="batch"):
        torch.randn(5, generator=placeholder)
    with batched.SeedDraws(placeholder, gens, 4):
        pairs = torch.rand((2, 12), generator=placeholder)  # a (2, K * B) pair of times
    expected = torch.cat([torch.rand((2, 4), generator=torch.Generator().manual_seed(s))
                          for s in SEEDS], dim=1)  # fmt: skip
    torch.testing.assert_close(pairs, expected, atol=0, rtol=0)
    dropping = [nets.ConditionalMLP(2, 3, hidden=8, depth=1, dropout=0.1) for _ in SEEDS]
    with pytest.raises(TypeError, match="dropout"):
        batched.stack_networks(dropping)
    with pytest.raises(TypeError, match="cannot stack Conv1d"):
        batched.stack_networks([torch.nn.Sequential(torch.nn.Conv1d(2, 2, 3)) for _ in SEEDS])


def test_the_toy_runner_trains_seeds_together_as_it_would_alone():
    """``python -m toyexp`` trains the seeds of a narrow network together (``run_seeds``): each
    seed's metrics are exactly those of the network ``run_job`` trains alone, and the work
    units keep every distilled or wide network alone."""
    from toyexp import runner

    specs = [runner.parse_spec(s) for s in ("mip", "mip@1", "flow@9:zero", "ctm")]
    jobs = runner.make_jobs(["reconstruction:report"], specs, seeds=[0, 1, 2], steps=[20],
                            conds=None, losses=["l2"], full=False)  # fmt: skip
    groups = runner.network_groups(jobs)
    assert sorted(len(g) for g in groups) == [1, 1, 1, 3, 3]  # CTM distils a flow: alone
    assert all(len(g) == 1 for g in runner.network_groups(jobs, batch_seeds=False))
    wide = runner.make_jobs(["reconstruction:report"], specs[:1], seeds=[0, 1], steps=[20],
                            conds=None, losses=["l2"], full=True)  # fmt: skip
    assert all(len(g) == 1 for g in runner.network_groups(wide))  # 256 wide: in turn
    mip = next(g for g in groups if g[0].specs[0].name == "mip")
    together = runner.run_seeds(mip)
    for job, result in zip(mip, together, strict=True):
        alone = runner.run_job(job)
        assert [r["seed"] for r in result["rows"]] == [job.seed] * 2
        for row, ref in zip(result["rows"], alone["rows"], strict=True):
            assert row["l2"] == ref["l2"], (job.seed, row["objective"])  # one numeric path
    with pytest.raises(ValueError, match="only in their seed"):
        runner.run_seeds((mip[0], replace(mip[1], cond="concat")))


def test_the_roofline_counts_a_training_step_of_forward_and_backward_matmuls():
    """``python -m toyexp.bench --roofline``'s FLOP per step, for the default reconstruction
    network: a forward pass costs 2 B sum(in * out) over its linear layers; the backward adds
    one to two times that (the weight gradients, and the input gradients of every layer whose
    input needs one), so a step lies between 2x and 3x the forward pass, and MIP's two passes
    cost exactly twice regression's one."""
    from toyexp import bench, runner

    spec = runner.parse_spec("regression")
    (job,) = runner.make_jobs(["reconstruction:report"], [spec], seeds=[0], steps=[None],
                              conds=None, losses=["l2"], full=False)  # fmt: skip
    net = runner.network(job, objectives.get("regression"))
    batch = job.resolved_config().batch_size
    forward = 2 * batch * sum(m.in_features * m.out_features for m in net.modules()
                              if isinstance(m, torch.nn.Linear))  # fmt: skip
    step = bench._flop_per_step(job, "regression", {})
    assert 2 * forward < step <= 3 * forward
    assert bench._flop_per_step(job, "mip", {}) == 2 * step


@pytest.mark.parametrize(
    "argv, message",
    [
        (["--full"], "--full goes with --roofline"),
        (["--roofline", "--task", "lie"], "--roofline times the whole run"),
        (["--steps", "0"], "argument --steps: expected an integer >= 1, got '0'"),
    ],
)
def test_bench_cli_refuses_options_it_would_ignore(argv, message, capsys):
    from toyexp import bench

    with pytest.raises(SystemExit) as exit_info:
        bench.main(argv)
    assert exit_info.value.code == 2 and message in capsys.readouterr().err
