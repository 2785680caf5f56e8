"""Train every (task, objective, conditioning, loss, seed) combination and evaluate it.

The command line is ``python -m toyexp`` (``toyexp/__main__.py``); this module holds the parts
it is built from, usable from notebooks too (``toyexp.tables`` summarises and prints the rows):

    specs = [parse_spec("regression"), parse_spec("flow@9:zero")]
    jobs = make_jobs(["reconstruction:report"], specs, seeds=[0], steps=[None],
                     conds=["film"], losses=["l2"], full=False)
    results = [run_job(job) for job in jobs]

Objective specs: ``name[variant]@nfe:noise``, every part but the name optional.

- ``name`` is a name ``toyexp.gcp.objectives.get`` resolves (the paper's ten, the shortcut policies
  ``ctm``, ``lmd``, ``meanflow``, any objective file added to that folder); ``[variant]`` a
  value of its ``VARIANTS`` (e.g. ``tsd[appendix]``) or a label of its ``NAMED_OPTIONS``
  (``straight_flow[toy_code]``, the authors' toy code's "straight flow",
  ``interpolant_input=True``).
- ``@nfe`` samples with that many function evaluations (``flow@1``, ``mip@1`` = the one-step
  read-out); the objective's default otherwise.
- ``:noise`` is a sampler noise mode (``flow@9:zero`` integrates from z = 0), or ``mean``: the
  average of ``n_draws`` samples with Gaussian z, whose per-point standard deviation is also
  kept (``flow@9:mean``). Without it the sampler's default is used (flow: one z ~ N(0, I)).

Specs that differ only in ``@nfe``/``:noise`` are read-outs of one trained network: ``mip`` and
``mip@1`` train once. Every network starts from ``torch.manual_seed(seed)``; ``fit`` gets the
same ``seed``; sampling uses a generator seeded with ``10_000 + seed``; the data of a task
configuration are fixed (``Config.data_seed``), so seeds vary initialisation and noise only.

Objectives that distil a trained network (``TEACHER``: CTM and LMD distil a flow) get it as
``teacher=``: the network the teacher's own job trains (same seed, data and budget; cached per
process, so one flow serves as every distilled row's teacher and the flow row), frozen. Their
``train_s`` is end to end, the teacher's training time (also in ``teacher_s``) plus their own.
Flow-map objectives (``OBS_EXTRA``) get a network with that many more observation inputs.
``python -m toyexp --shortcuts`` compares them with flow and MIP (claim S1, ``SHORTCUT_*``).

Two ways to train, one trainer and one numeric path (``toyexp.gcp.train``). ``run_job`` trains one
network alone; ``run_seeds`` trains the seeds of one network together (``train.fit_seeds``), in
less time where the network is narrow (``BATCH_SEEDS_UP_TO``). Each seed's network is bit for
bit the one ``run_job`` trains, so ``--seeds 0`` and ``--seeds 0 1 2`` give the same seed-0 rows.
``network_groups`` decides which jobs go together. ``Job.device`` is where the networks train.
"""

import re
import time
from collections import defaultdict
from dataclasses import dataclass, replace
from functools import lru_cache

import torch

from . import tasks
from .gcp import nets, objectives, train

CONDS = ("film", "concat")
LOSSES = ("l2", "l1")
FULL_SIZE = {"hidden": 256, "depth": 3}
# Seeds train together up to this width, where batching them saves time and wider it does not
# (``python -m toyexp.bench --batching`` measures both on the machine at hand).
BATCH_SEEDS_UP_TO = 64
# --full defaults: the report's five modes (regression, flow, its "straight flow", MIP, MIP one
# step) plus the free flow read-out from z = 0, on the configurations 50 samples can resolve
# (the report configurations sit at chance at any training length; sin(1/x) is about a small
# network, so it stays in the default run and the steps sweep).
FULL_TASKS = ("reconstruction", "projection:resolvable", "lie:resolvable")
FULL_OBJECTIVES = (
    "regression",
    "flow@9",
    "flow@9:zero",
    "straight_flow[toy_code]@9",
    "mip",
    "mip@1",
)
# --shortcuts defaults (claim S1): the few-step shortcut policies at their default 2 jumps (a
# sample from z ~ N(0, I), and the free read-out from z = 0) beside MIP (2 passes) and flow at 9
# and at 2 Euler steps, on the three tasks 50 samples can resolve.
SHORTCUT_TASKS = FULL_TASKS
SHORTCUT_OBJECTIVES = (
    "flow@9",
    "flow@2",
    "mip",
    "ctm",
    "lmd",
    "meanflow",
    "ctm:zero",
    "lmd:zero",
    "meanflow:zero",
)
SPEC_PATTERN = re.compile(
    r"^(?P<name>[a-z_][a-z0-9_.]*)(\[(?P<variant>[a-z_]+)\])?(@(?P<nfe>\d+))?(:(?P<noise>[a-z]+))?$"
)


@dataclass(frozen=True)
class Spec:
    """One objective read-out: ``label`` as typed, and what it means."""

    label: str
    name: str
    variant: str | None = None
    nfe: int | None = None
    noise: str | None = None

    @property
    def hparams(self) -> dict:
        """Keyword arguments for both ``loss`` and ``sample``."""
        if self.variant is None:
            return {}
        named = objectives.declared(objectives.get(self.name), "NAMED_OPTIONS")
        return named.get(self.variant, {"variant": self.variant})

    @property
    def net_key(self) -> tuple[str, str | None]:
        """Specs with the same key share one trained network."""
        return (self.name, self.variant)


def parse_spec(text: str) -> Spec:
    """``"flow@9:zero" -> Spec(...)``; ``ValueError`` naming the valid choices otherwise."""
    match = SPEC_PATTERN.match(text)
    if match is None:
        raise ValueError(f"bad objective spec {text!r}; expected name[variant]@nfe:noise")
    name, variant, nfe, noise = match.group("name", "variant", "nfe", "noise")
    module = objectives.get(name)  # ValueError naming the valid choices
    if variant is not None:
        named = objectives.declared(module, "NAMED_OPTIONS")
        valid = [*objectives.declared(module, "VARIANTS"), *named]
        if variant not in valid:
            shown = ", ".join(valid) or "none"
            raise ValueError(f"{name}: unknown variant {variant!r}; valid: {shown}")
    nfe = None if nfe is None else int(nfe)
    if nfe is not None and nfe not in module.VALID_NFE:
        raise ValueError(f"{name}: invalid nfe {nfe}; valid: {module.VALID_NFE}")
    modes = module.NOISE_MODES
    if noise is not None and noise not in modes and not (noise == "mean" and "gaussian" in modes):
        valid = list(modes) + (["mean"] if "gaussian" in modes and "mean" not in modes else [])
        raise ValueError(f"{name}: invalid noise {noise!r}; valid: {', '.join(valid)}")
    return Spec(text, name, variant, nfe, noise)


def task_configs(selector: str) -> list[tuple[str, str]]:
    """``"projection" -> [("projection", "resolvable"), ("projection", "report")]``;
    ``"projection:report" -> [("projection", "report")]``; ``"all"`` -> every pair."""
    if selector == "all":
        return [(name, c) for name, module in tasks.TASKS.items() for c in module.CONFIGS]
    name, _, config = selector.partition(":")
    module = tasks.get(name)
    if config and config not in module.CONFIGS:
        raise ValueError(f"{name}: unknown config {config!r}; valid: {', '.join(module.CONFIGS)}")
    return [(name, config)] if config else [(name, c) for c in module.CONFIGS]


@dataclass(frozen=True)
class Job:
    """One network to train and the read-outs to evaluate from it."""

    task: str
    config: str
    cond: str
    loss: str
    seed: int
    steps: int | None  # None: the configuration's own
    full: bool
    specs: tuple[Spec, ...]
    device: str = "cpu"  # where the network trains (``train.OptimConfig.device``)

    def resolved_config(self) -> tasks.Config:
        """The task configuration with ``--full`` and ``--steps`` applied."""
        config = tasks.get(self.task).CONFIGS[self.config]
        if self.full:
            config = replace(config, steps=config.full_steps, **FULL_SIZE)
        return config if self.steps is None else replace(config, steps=self.steps)

    @property
    def cost(self) -> float:
        """Relative training cost, to start the longest jobs first."""
        config, module = self.resolved_config(), objectives.get(self.specs[0].name)
        passes = objectives.declared(module, "TRAIN_PASSES")
        passes += 1 if objectives.declared(module, "TEACHER") else 0
        return config.steps * passes * config.batch_size * config.hidden


def make_jobs(
    selectors, specs, *, seeds, steps, conds, losses, full: bool, device: str = "cpu"
) -> list[Job]:
    """Every combination, one job per trained network, longest first. Empty ``specs``: each
    task's own ``OBJECTIVES``; ``conds=None``: each configuration's own ``conds``; ``device``:
    where they train."""
    jobs = []
    for selector in selectors:
        for task, config in task_configs(selector):
            task_specs = specs or [parse_spec(s) for s in tasks.get(task).OBJECTIVES]
            grouped: dict[tuple, list[Spec]] = defaultdict(list)
            for spec in task_specs:
                grouped[spec.net_key].append(spec)
            for group in grouped.values():
                for n_steps in steps:
                    for cond in conds or tasks.get(task).CONFIGS[config].conds:
                        for loss in losses:
                            for seed in seeds:
                                jobs.append(Job(task, config, cond, loss, seed, n_steps, full,
                                                tuple(group), device))  # fmt: skip
    return sorted(jobs, key=lambda job: -job.cost)


@lru_cache(maxsize=8)
def task_data(task: str, config: str) -> tasks.Data:
    """The (deterministic) data of a task configuration, built once per process."""
    module = tasks.get(task)
    cfg = module.CONFIGS[config]
    return module.make_data(cfg.data_seed, cfg)


def predict(spec: Spec, net, data: tasks.Data, n_draws: int, generator) -> tuple:
    """``(pred (M, *act_shape), std or None)`` of one read-out on the evaluation points."""
    module = objectives.get(spec.name)
    kwargs = {"nfe": spec.nfe, "generator": generator, **spec.hparams}
    device = next(net.parameters()).device
    obs, shape = data.eval_obs.to(device), data.act_shape
    if spec.noise != "mean":
        return module.sample(net, obs, shape, noise=spec.noise, **kwargs).cpu(), None
    # The mean over z, with the spread: n_draws Gaussian samples per point in one batch.
    draws = module.sample(net, obs.repeat(n_draws, 1), shape, noise="gaussian", **kwargs)
    draws = draws.view(n_draws, *obs.shape[:1], *shape)
    return draws.mean(dim=0).cpu(), draws.std(dim=0).cpu()


def network(job: Job, objective) -> torch.nn.Module:
    """``job``'s untrained network for ``objective``, initialised from ``torch.manual_seed(seed)``
    (on the CPU; ``train.fit`` moves it to ``job.device``)."""
    config, data = job.resolved_config(), task_data(job.task, job.config)
    torch.manual_seed(job.seed)
    return nets.ConditionalMLP(
        data.train_obs.shape[1] + objectives.declared(objective, "OBS_EXTRA"),
        data.act_shape,
        hidden=config.hidden,
        depth=config.depth,
        cond=job.cond,
    )


def optim_config(job: Job) -> train.OptimConfig:
    """The optimisation of ``job``: its configuration's budget, on its device."""
    config = job.resolved_config()
    return train.OptimConfig(steps=config.steps, batch_size=config.batch_size, lr=config.lr,
                             device=job.device)  # fmt: skip


def _train(job: Job, name: str, hparams: dict) -> tuple:
    """``(net, history, seconds)``: objective ``name`` trained for ``job``'s task and budget."""
    data, objective = task_data(job.task, job.config), objectives.get(name)
    net = network(job, objective)
    start = time.perf_counter()
    history = train.fit(objective, net, (data.train_obs, data.train_act), optim_config(job),
                        seed=job.seed, progress=False, norm=job.loss, **hparams)  # fmt: skip
    return net, history, time.perf_counter() - start


def _train_seeds(jobs: tuple[Job, ...], name: str, hparams: dict) -> list[tuple]:
    """``_train`` of every job of ``jobs`` (one network, several seeds) at once, through
    ``train.fit_seeds``; each seed's seconds are an equal share of the batch's."""
    data, objective = task_data(jobs[0].task, jobs[0].config), objectives.get(name)
    trained = [network(job, objective) for job in jobs]
    start = time.perf_counter()
    histories = train.fit_seeds(objective, trained, [(data.train_obs, data.train_act)] * len(jobs),
                                optim_config(jobs[0]), seeds=[job.seed for job in jobs],
                                progress=False, norm=jobs[0].loss, **hparams)  # fmt: skip
    share = (time.perf_counter() - start) / len(jobs)
    return [(net, history, share) for net, history in zip(trained, histories, strict=True)]


# Teachers trained in this process, by (job without specs, objective name): the toy runner's
# store for ``objectives.teacher_kwargs`` (toy networks train in seconds and have no cache on
# disk; every process that needs a teacher trains it once, bit for bit the same network).
TEACHERS: dict[tuple, tuple] = {}


def trained_teacher(job: Job, name: str) -> tuple:
    """``_train`` of the teacher objective ``name`` for ``job``'s task, seed and budget, trained
    once per process and key: a flow trained for a seed is every distilled row's teacher (and
    the flow row's network when its job runs later in this process; trained alone, in another
    process or among its seeds, it is bit for bit the same network)."""
    key = (replace(job, specs=()), name)
    if key not in TEACHERS:
        TEACHERS[key] = _train(job, name, {})
    return TEACHERS[key]


def warm_up(jobs) -> None:
    """Train each objective of ``jobs`` for 2 steps, untimed and uncached, so that the one-time
    costs of a process (first allocations, the forward-mode rules a JVP loads) fall in no timed
    network."""
    for job in {job.specs[0].name: job for job in jobs}.values():
        short, name = replace(job, steps=2), job.specs[0].name
        extra, _ = objectives.teacher_kwargs(name, lambda t, short=short: _train(short, t, {})[::2])
        _train(short, name, {**job.specs[0].hparams, **extra})


def run_job(job: Job) -> dict:
    """Train one network and evaluate its read-outs.

    Returns ``{"rows": [one metrics dict per read-out], "preds": {label: {"pred", "std"}}}``.
    """
    torch.set_num_threads(1)
    first = job.specs[0]
    timing = {}
    kept = TEACHERS.get((replace(job, specs=()), first.name)) if not first.hparams else None
    extra, teacher_s = objectives.teacher_kwargs(
        first.name, lambda name: trained_teacher(job, name)[::2]
    )
    if extra:
        net, history, own_s = _train(job, first.name, {**first.hparams, **extra})
        train_s, timing = teacher_s + own_s, {"teacher_s": teacher_s}
    elif kept is not None:  # this flow was trained already, as a teacher
        net, history, train_s = kept
    else:
        net, history, train_s = _train(job, first.name, first.hparams)
    return _evaluate(job, net, history, train_s, timing)


def run_seeds(jobs: tuple[Job, ...]) -> list[dict]:
    """``run_job`` for jobs that differ only in their seed, their networks trained together
    (``_train_seeds``); one result per job, in order. Distilled objectives (``TEACHER``) train
    alone (``run_job``)."""
    torch.set_num_threads(1)
    first = jobs[0].specs[0]
    if any(replace(job, seed=0) != replace(jobs[0], seed=0) for job in jobs):
        raise ValueError("run_seeds takes jobs that differ only in their seed")
    if objectives.declared(objectives.get(first.name), "TEACHER") is not None:
        raise ValueError(f"{first.name} distils a teacher: train it with run_job")
    trained = _train_seeds(jobs, first.name, first.hparams)
    return [
        _evaluate(job, *net_history_s, {}) for job, net_history_s in zip(jobs, trained, strict=True)
    ]


def _evaluate(job: Job, net, history: list[float], train_s: float, timing: dict) -> dict:
    """``run_job``'s result for ``job``'s trained ``net``: one metrics row per read-out."""
    module, config = tasks.get(job.task), job.resolved_config()
    data = task_data(job.task, job.config)
    rows, preds = [], {}
    for spec in job.specs:
        start = time.perf_counter()
        generator = torch.Generator(next(net.parameters()).device).manual_seed(10_000 + job.seed)
        pred, std = predict(spec, net, data, config.n_draws, generator)
        metrics = module.evaluate(pred, data, std=std)
        rows.append(
            {
                "task": job.task,
                "config": job.config,
                "objective": spec.label,
                "cond": job.cond,
                "loss": job.loss,
                "steps": config.steps,
                "seed": job.seed,
                "train_s": train_s,
                **timing,
                "eval_s": time.perf_counter() - start,
                "final_loss": sum(history[-50:]) / len(history[-50:]),
                **metrics,
            }
        )
        preds[spec.label] = {"pred": pred, "std": std}
    return {"job": job, "rows": rows, "preds": preds}


def network_groups(jobs: list[Job], batch_seeds: bool = True) -> list[tuple[Job, ...]]:
    """``jobs`` as units of work, dearest first: with ``batch_seeds``, the seeds of a network at
    most ``BATCH_SEEDS_UP_TO`` wide and with no teacher go together (``run_seeds``); every other
    job goes alone."""
    groups: dict[Job, list[Job]] = defaultdict(list)
    for job in jobs:
        together = (
            batch_seeds
            and job.resolved_config().hidden <= BATCH_SEEDS_UP_TO
            and objectives.declared(objectives.get(job.specs[0].name), "TEACHER") is None
        )
        groups[replace(job, seed=0) if together else job].append(job)
    return sorted((tuple(g) for g in groups.values()), key=lambda g: -sum(j.cost for j in g))


def run_indexed_group(item: tuple[int, tuple[Job, ...]]) -> tuple[int, list[dict]]:
    """``(index, results)`` for the item ``(index, group)``, a unit of ``network_groups``
    (``run_seeds``, or ``run_job`` for a single job) whose results may come back in any order,
    with predictions as numpy arrays, cheap to send between processes (a module function, not
    one of ``__main__``: spawned workers cannot import a package's ``__main__``)."""
    index, group = item
    results = run_seeds(group) if len(group) > 1 else [run_job(group[0])]
    for result in results:
        result["preds"] = {
            label: {k: None if v is None else v.numpy() for k, v in p.items()}
            for label, p in result["preds"].items()
        }
    return index, results
