"""Train every (task, objective, conditioning, loss, seed) combination and tabulate the metrics.

The command line is ``python -m toyexp`` (``toyexp/__main__.py``); this module holds the parts
it is built from, usable from notebooks too:

    specs = [parse_spec("regression"), parse_spec("flow@9:zero")]
    jobs = make_jobs(["reconstruction:report"], specs, seeds=[0], steps=[None],
                     conds=["film"], losses=["l2"], full=False)
    results = [run_job(job) for job in jobs]

Objective specs: ``name[variant]@nfe:noise``, every part but the name optional.

- ``name`` is a name ``toyexp.objectives.get`` resolves (the paper's ten, the shortcut policies
  ``ctm``, ``lmd``, ``meanflow``, any objective file added to that folder); ``[variant]`` a
  value of its ``VARIANTS`` (e.g. ``tsd[appendix]``), or ``straight_flow[toy_code]``, the
  authors' toy code's "straight flow" (``interpolant_input=True``, see
  ``toyexp/objectives/straight_flow.py``).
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
"""

import math
import re
import time
from collections import defaultdict
from dataclasses import dataclass, replace
from functools import lru_cache
from pathlib import Path

import torch

from . import nets, objectives, records, tasks, train

CONDS = ("film", "concat")
LOSSES = ("l2", "l1")
FULL_SIZE = {"hidden": 256, "depth": 3}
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
# Named options that are not a ``VARIANTS`` entry of their objective.
EXTRA_VARIANTS = {("straight_flow", "toy_code"): {"interpolant_input": True}}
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
        return EXTRA_VARIANTS.get((self.name, self.variant), {"variant": self.variant})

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
        valid = list(getattr(module, "VARIANTS", ())) + [v for n, v in EXTRA_VARIANTS if n == name]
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

    def resolved_config(self) -> tasks.Config:
        """The task configuration with ``--full`` and ``--steps`` applied."""
        config = tasks.get(self.task).CONFIGS[self.config]
        if self.full:
            config = replace(config, steps=config.full_steps, **FULL_SIZE)
        return config if self.steps is None else replace(config, steps=self.steps)

    @property
    def cost(self) -> float:
        """Relative training cost, to start the longest jobs first."""
        config = self.resolved_config()
        passes = 1 if self.specs[0].name in ("regression", "flow", "straight_flow") else 2
        passes += 1 if getattr(objectives.get(self.specs[0].name), "TEACHER", None) else 0
        return config.steps * passes * config.batch_size * config.hidden


def make_jobs(selectors, specs, *, seeds, steps, conds, losses, full: bool) -> list[Job]:
    """Every combination, one job per trained network, longest first. Empty ``specs``: each
    task's own ``OBJECTIVES``; ``conds=None``: each configuration's own ``conds``."""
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
                                jobs.append(
                                    Job(task, config, cond, loss, seed, n_steps, full, tuple(group))
                                )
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


def _train(job: Job, name: str, hparams: dict) -> tuple:
    """``(net, history, seconds)``: objective ``name`` trained for ``job``'s task and budget."""
    config = job.resolved_config()
    data = task_data(job.task, job.config)
    objective = objectives.get(name)
    device = train.training_device()  # $TRAINING_DEVICE (--device), else the CPU
    torch.manual_seed(job.seed)
    net = nets.ConditionalMLP(
        data.train_obs.shape[1] + getattr(objective, "OBS_EXTRA", 0),
        data.act_shape,
        hidden=config.hidden,
        depth=config.depth,
        cond=job.cond,
    ).to(device)
    start = time.perf_counter()
    history = train.fit(
        objective,
        net,
        data.train_obs.to(device),
        data.train_act.to(device),
        steps=config.steps,
        batch_size=config.batch_size,
        lr=config.lr,
        seed=job.seed,
        progress=False,
        norm=job.loss,
        **hparams,
    )
    return net, history, time.perf_counter() - start


# Teachers trained in this process, by (job without specs, objective name).
TEACHERS: dict[tuple, tuple] = {}


def trained_teacher(job: Job, name: str) -> tuple:
    """``_train`` of the teacher objective ``name`` for ``job``'s task, seed and budget, kept for
    the process: a flow trained for a seed is every distilled row's teacher and, when its own
    job comes later (``make_jobs`` starts with the dearer distilled jobs), the flow row's net."""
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
        teacher_name = getattr(objectives.get(name), "TEACHER", None)
        extra = {} if teacher_name is None else {"teacher": _train(short, teacher_name, {})[0]}
        _train(short, name, {**job.specs[0].hparams, **extra})


def run_job(job: Job) -> dict:
    """Train one network and evaluate its read-outs.

    Returns ``{"rows": [one metrics dict per read-out], "preds": {label: {"pred", "std"}}}``.
    """
    torch.set_num_threads(1)
    module = tasks.get(job.task)
    config = job.resolved_config()
    data = task_data(job.task, job.config)
    first = job.specs[0]
    teacher_name, timing = getattr(objectives.get(first.name), "TEACHER", None), {}
    kept = TEACHERS.get((replace(job, specs=()), first.name)) if not first.hparams else None
    if teacher_name is not None:
        teacher, _, teacher_s = trained_teacher(job, teacher_name)
        teacher.requires_grad_(False)  # trained already; the student's loss only reads it
        net, history, own_s = _train(job, first.name, {**first.hparams, "teacher": teacher})
        train_s, timing = teacher_s + own_s, {"teacher_s": teacher_s}
    elif kept is not None:  # this flow was trained already, as a teacher
        net, history, train_s = kept
    else:
        net, history, train_s = _train(job, first.name, first.hparams)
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


def run_job_portable(job: Job) -> dict:
    """``run_job`` with predictions as numpy arrays, cheap to send between processes (a module
    function, not one of ``__main__``: spawned workers cannot import a package's ``__main__``)."""
    result = run_job(job)
    result["preds"] = {
        label: {k: None if v is None else v.numpy() for k, v in p.items()}
        for label, p in result["preds"].items()
    }
    return result


def reference_rows(task: str, config: str, seeds) -> list[dict]:
    """Rows for predictions needing no training: ``ref:truth`` (the target itself),
    ``ref:zero`` (0 everywhere) and ``ref:gaussian`` (i.i.d. N(0, rms^2) with the target's
    rms, seeded per seed): the perfect score and two chance levels of every metric."""
    module, data = tasks.get(task), task_data(task, config)
    rms = data.eval_act.square().mean().sqrt()
    rows = []
    for seed in seeds:
        gen = torch.Generator().manual_seed(20_000 + seed)
        refs = {
            "ref:truth": data.eval_act,
            "ref:zero": torch.zeros_like(data.eval_act),
            "ref:gaussian": rms * torch.randn(data.eval_act.shape, generator=gen),
        }
        for label, pred in refs.items():
            rows.append(
                {
                    "task": task,
                    "config": config,
                    "objective": label,
                    "cond": "-",
                    "loss": "-",
                    "steps": 0,
                    "seed": seed,
                    **module.evaluate(pred, data),
                }
            )
    return rows


GROUP_KEYS = ("task", "config", "objective", "cond", "loss", "steps")
RUN_KEYS = ("seed", "train_s", "eval_s", "final_loss")


def summarize(rows: list[dict]) -> list[dict]:
    """Mean and standard deviation over seeds of every metric, one row per group of
    ``GROUP_KEYS``, in first-seen order (``records.mean_std``). Keys ``<metric>_mean``,
    ``<metric>_std``, ``n``."""
    return records.mean_std(rows, GROUP_KEYS, skip=("seed",))


def fmt(mean: float, std: float, n: int = 2) -> str:
    """``"0.0123 ± 0.0004"``, with fewer decimals for large values; the bare mean when it
    comes from ``n = 1`` seed (there is no spread to show)."""
    if math.isnan(mean):
        return "-"
    digits = 0 if abs(mean) >= 100 else 3 if abs(mean) >= 1 else 4
    if n < 2:
        return f"{mean:.{digits}f}"
    return f"{mean:.{digits}f} ± {std:.{digits}f}"


def table(summary: list[dict], metrics, show: tuple[str, ...]) -> str:
    """A plain-text table: one line per summary row, ``metrics`` as mean ± std columns (the
    bare value for a single seed, with ``(1 seed)`` in the header when no row has more);
    ``show`` lists the grouping keys that vary and so get their own column."""
    single = all(r.get("n", 2) < 2 for r in summary)
    head = ["objective (1 seed)" if single else "objective", *show, *metrics]
    lines = [
        [
            r["objective"],
            *(str(r[k]) for k in show),
            *(fmt(r[f"{m}_mean"], r[f"{m}_std"], r.get("n", 2)) for m in metrics),
        ]
        for r in summary
    ]
    widths = [max(len(x) for x in col) for col in zip(head, *lines, strict=True)]
    render = [
        "  ".join(
            x.ljust(w) if i == 0 else x.rjust(w)
            for i, (x, w) in enumerate(zip(line, widths, strict=True))
        )
        for line in [head, *lines]
    ]
    return "\n".join([render[0], "-" * len(render[0]), *render[1:]])


def plot_steps(summary: list[dict], metrics, title: str, path: Path):
    """Each metric (mean ± std over seeds) against training steps, one line per objective,
    conditioning and loss."""
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(1, len(metrics), figsize=(4.2 * len(metrics) + 2.6, 3.6))
    axes = [axes] if len(metrics) == 1 else list(axes)
    lines: dict[tuple, list[dict]] = defaultdict(list)
    for row in summary:
        if not row["objective"].startswith("ref:"):
            lines[(row["objective"], row["cond"], row["loss"])].append(row)
    one_setting = len({key[1:] for key in lines}) == 1
    for ax, metric in zip(axes, metrics, strict=True):
        for (objective, cond, loss), rows in lines.items():
            rows = sorted(rows, key=lambda r: r["steps"])
            ax.errorbar(
                [r["steps"] for r in rows],
                [r[f"{metric}_mean"] for r in rows],
                yerr=[r[f"{metric}_std"] for r in rows],
                marker="o",
                capsize=2,
                linestyle="-" if cond in ("film", "-") else "--",
                label=objective if one_setting else f"{objective} {cond} {loss}",
            )
        steps = sorted({r["steps"] for rows in lines.values() for r in rows})
        values = [r[f"{metric}_mean"] for rows in lines.values() for r in rows]
        values = [v for v in values if v > 0 and not math.isnan(v)]
        ax.set_xscale("log")
        ax.set_xticks(steps, [str(s) for s in steps])
        ax.xaxis.set_minor_locator(plt.NullLocator())
        if values and max(values) > 10 * min(values):  # log only across a decade or more
            ax.set_yscale("log")
        ax.set_xlabel("training steps")
        ax.set_title(metric)
    axes[-1].legend(fontsize=7, loc="upper left", bbox_to_anchor=(1.02, 1.0))
    fig.suptitle(title)
    fig.tight_layout()
    fig.savefig(path, dpi=80)
    plt.close(fig)
