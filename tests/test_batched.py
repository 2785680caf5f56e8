"""Several seeds trained as one batched model (``train.fit_seeds``) end where separate ``fit``
runs end, per seed; and the fused optimiser is the same update."""

from dataclasses import replace

import pytest
import torch

from toyexp import batched, nets, objectives, train

SEEDS = [3, 4, 5]
# Every option that touches the update: EMA with warm-up, AdamW, a schedule with warm-up, and
# a clip small enough to act at every step (it is per seed in the batched model).
OPTIONS = dict(steps=15, batch_size=16, lr=1e-3, ema=0.9, ema_warmup=True, weight_decay=1e-4,
               lr_schedule="cosine", warmup=0.2, grad_clip=0.05, progress=False)  # fmt: skip
# Batched and separate matmuls round differently (~1e-7 relative per operation); over 15 steps
# that stays far below 1e-5, while a wrong draw or a shared gradient moves weights by ~1e-3.
ATOL = 1e-5


def build(name: str, seed: int, act_shape=(3, 2)) -> nets.ConditionalMLP:
    torch.manual_seed(seed)
    extra = getattr(objectives.get(name), "OBS_EXTRA", 0)
    return nets.ConditionalMLP(2 + extra, act_shape, hidden=16, depth=2)


def datasets(n: int = 40):
    gen = torch.Generator().manual_seed(0)
    return [(torch.randn(n, 2, generator=gen), torch.randn(n, 3, 2, generator=gen)) for _ in SEEDS]


@pytest.mark.parametrize("name", ["regression", "flow", "mip", "tsd", "mip_obs", "ctm", "meanflow"])
def test_batched_seeds_equal_separate_runs(name):
    data = datasets()
    teachers = None
    if getattr(objectives.get(name), "TEACHER", None):
        teachers = [build("flow", 100 + s).requires_grad_(False) for s in SEEDS]
    separate = []
    for k, ((obs, act), seed) in enumerate(zip(data, SEEDS, strict=True)):
        net = build(name, seed)
        extra = {"teacher": teachers[k]} if teachers else {}
        separate.append((train.fit(name, net, obs, act, seed=seed, **OPTIONS, **extra), net))
    together = [build(name, s) for s in SEEDS]
    extra = {"teacher": teachers} if teachers else {}
    histories = train.fit_seeds(name, together, [d[0] for d in data], [d[1] for d in data],
                                seeds=SEEDS, **OPTIONS, **extra)  # fmt: skip
    for (history, net), batched_history, batched_net in zip(
        separate, histories, together, strict=True
    ):
        torch.testing.assert_close(torch.tensor(batched_history), torch.tensor(history),
                                   atol=ATOL, rtol=1e-5)  # fmt: skip
        for p, q in zip(net.state_dict().values(), batched_net.state_dict().values(), strict=True):
            torch.testing.assert_close(q, p, atol=ATOL, rtol=0)
    # The seeds really differ: a batched model that shared one seed's noise would not pass above.
    assert histories[0] != histories[1]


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


def test_fused_adam_is_the_same_update_and_deterministic():
    obs, act = datasets()[0]
    runs = []
    for fused in (False, True, True):
        net = build("mip", 0)
        history = train.fit("mip", net, obs, act, seed=0, fused=fused, **OPTIONS)
        runs.append((history, [p.detach().clone() for p in net.parameters()]))
    (foreach, w0), (fused, w1), (again, w2) = runs
    assert fused == again and all(torch.equal(a, b) for a, b in zip(w1, w2, strict=True))
    torch.testing.assert_close(torch.tensor(fused), torch.tensor(foreach), atol=ATOL, rtol=1e-5)
    for a, b in zip(w0, w1, strict=True):
        torch.testing.assert_close(b, a, atol=ATOL, rtol=0)


def test_the_toy_runner_trains_seeds_together_as_it_would_alone():
    """``python -m toyexp`` trains the seeds of a narrow network together (``run_seeds``): each
    seed's metrics are those of the network ``run_job`` trains alone, and the work units keep
    every distilled or wide network alone."""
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
            # fit_seeds and the fused update round differently from fit (~1e-6 after 20
            # steps, test_batched_seeds_equal_separate_runs); another seed's network differs
            # by ~1e-1.
            assert row["l2"] == pytest.approx(ref["l2"], rel=1e-4), (job.seed, row["objective"])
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
