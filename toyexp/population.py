"""Population optima of every objective on two 1-D conditional toys (claims T1-T4).

    python -m toyexp.population [--seed 0] [--shortcuts] [--objectives NAME ...]
    python -m toyexp.population --out toyexp/results   # the committed population.csv / .png
    python -m toyexp.population --rows regression      # one row of that table (each trains alone)

Toys (o ~ U[-1, 1], N = 4096 training pairs):

- **bimodal**: a = +1 with probability p(o) = (1 + 0.7 o) / 2, else a = -1. The conditional
  mean is E[a | o] = 0.7 o, a value the data never takes.
- **unimodal**: a = mu(o) + 0.05 eps with mu(o) = sin(2 o), eps ~ N(0, 1).

``circle_data`` is a 2-D toy for notebook 03's second-pass lesson; the command does not use it.

Every objective trains with the same small network and budget; then, on a grid of observations
o in {-0.6, -0.3, 0, 0.3, 0.6}:

- ``first_pass_err``: max over the grid of |one-step read-out (``nfe=1``, z = 0) - E[a | o]| on
  the bimodal toy. T1-T3 predict ~0 for regression, SF and the first pass of every two-pass
  objective except MIP-NoSup (whose first pass has no target).
- ``full_err``: the same for the full default inference (z = 0 where the sampler takes noise).
- ``frac_plus_err``: max over the grid of |fraction of samples near +1 - p(o)|, with 2000
  samples per o from the default sampler (z ~ N(0, I) where it takes noise); ~0 only for a
  sampler that reproduces the mixture weights (T3: flow).
- ``frac_between``: fraction of those samples with |a| < 0.5, i.e. between the modes where the
  data has no mass: ~0 for a distribution fit, ~1 for a mean-seeking policy.
- ``sample_std``: mean over the grid of the per-o standard deviation of those samples: 0 for a
  deterministic policy (T4).
- ``z_std``: mean over the grid of the per-o standard deviation of the output when z ~ N(0, I)
  is fed to a sampler that accepts noise (flow, SF, TSD, MIP); empty otherwise. T2 predicts ~0
  for SF, whose optimum ignores z.
- ``samples``: (808, 2) pairs (o, a) of the default sampler on the bimodal toy, for the figure.
- ``unimodal_err``: max over the grid of |mean of the default sampler's output - mu(o)| on the
  unimodal toy (T1-T4: every objective recovers mu(o)).

``--shortcuts`` measures the few-step shortcut policies (CTM, LMD, MeanFlow at their default 2
jumps, claim S1) beside flow and MIP instead, all at lr 1e-3 (``SHORTCUT_CONFIG``: MeanFlow's
target contains the network's own derivative and at 2e-3 fits the mode weights poorly), and
writes ``population_shortcuts.csv`` and ``.png``. CTM and LMD distil a flow trained first on the
same data with the same seed (the ``flow`` row's network). For them ``first_pass_err`` is the
one-jump read-out from z = 0, not a first pass.
"""

import argparse
import csv
import math
import sys
import time
from dataclasses import asdict, dataclass
from pathlib import Path

import torch
from tqdm.auto import tqdm

from .gcp import nets, objectives, train
from .plumbing import cli, files, records

GRID = (-0.6, -0.3, 0.0, 0.3, 0.6)
MIXTURE_SLOPE = 0.7
CIRCLE_SPREAD = 0.5  # half-width in rad of the arc of actions at one o (circle_data)

# (row label, objective name, extra keyword arguments for loss and sample)
RUNS = (
    ("regression", "regression", {}),
    ("flow", "flow", {}),
    ("straight_flow", "straight_flow", {}),
    ("residual_regression", "residual_regression", {}),
    ("residual_regression[appendix]", "residual_regression", {"variant": "appendix"}),
    ("tsd", "tsd", {}),
    ("tsd[appendix]", "tsd", {"variant": "appendix"}),
    ("mip", "mip", {}),
    ("mip_dagger", "mip_dagger", {}),
    ("mip_nosup", "mip_nosup", {}),
    ("mip_nosup[end_to_end]", "mip_nosup", {"variant": "end_to_end"}),
    ("mip_obs", "mip_obs", {}),
    ("mip_dagger_obs", "mip_dagger_obs", {}),
)
# ``--shortcuts``: the distributional few-step policies beside flow and MIP (claim S1).
SHORTCUT_RUNS = (
    ("flow", "flow", {}),
    ("mip", "mip", {}),
    ("ctm", "ctm", {}),
    ("lmd", "lmd", {}),
    ("meanflow", "meanflow", {}),
)


@dataclass(frozen=True)
class Config:
    n_train: int = 4096
    hidden: int = 64
    depth: int = 2
    steps: int = 2000
    batch_size: int = 256
    lr: float = 2e-3
    n_samples: int = 2000


SHORTCUT_CONFIG = Config(lr=1e-3)


def bimodal_data(n: int, generator: torch.Generator) -> tuple[torch.Tensor, torch.Tensor]:
    """o ~ U[-1, 1]; a = +1 w.p. (1 + 0.7 o) / 2, else -1. Shapes (n, 1), (n, 1)."""
    obs = 2 * torch.rand(n, 1, generator=generator) - 1
    plus = torch.rand(n, 1, generator=generator) < (1 + MIXTURE_SLOPE * obs) / 2
    return obs, plus.float() * 2 - 1


def unimodal_data(n: int, generator: torch.Generator) -> tuple[torch.Tensor, torch.Tensor]:
    """o ~ U[-1, 1]; a = sin(2 o) + 0.05 eps. Shapes (n, 1), (n, 1)."""
    obs = 2 * torch.rand(n, 1, generator=generator) - 1
    return obs, torch.sin(2 * obs) + 0.05 * torch.randn(n, 1, generator=generator)


def circle_data(
    n: int, generator: torch.Generator, spread: float = CIRCLE_SPREAD
) -> tuple[torch.Tensor, torch.Tensor]:
    """o ~ U[-1, 1]; a = (cos theta, sin theta), theta = pi o + spread u, u ~ U[-1, 1].

    The 2-D toy of notebook 03 (not used by this module's command): every action lies on the
    unit circle (the data manifold), and at each o on an arc of half-width ``spread`` rad
    around angle pi o, so that a second pass has a direction along the manifold to keep and one
    off it (the radius) to remove. Draw order: o, then u. Shapes (n, 1), (n, 2).
    """
    obs = 2 * torch.rand(n, 1, generator=generator) - 1
    theta = math.pi * obs + spread * (2 * torch.rand(n, 1, generator=generator) - 1)
    return obs, torch.cat([torch.cos(theta), torch.sin(theta)], dim=1)


def _trained(name, hparams, obs, act, config: Config, seed: int) -> torch.nn.Module:
    """The objective's network trained on ``(obs, act)``; an objective that distils a trained
    network (``TEACHER``) first gets that one, trained the same way and frozen."""
    module = objectives.get(name)
    teacher, _ = objectives.teacher_kwargs(
        name, lambda t: (_trained(t, {}, obs, act, config, seed), 0.0)
    )
    torch.manual_seed(seed)
    width = 1 + objectives.declared(module, "OBS_EXTRA")  # a flow map also sees its time gap
    net = nets.ConditionalMLP(width, 1, hidden=config.hidden, depth=config.depth)
    optim = train.OptimConfig(steps=config.steps, batch_size=config.batch_size, lr=config.lr)
    train.fit(name, net, (obs, act), optim, seed=seed, progress=False, **hparams, **teacher)
    return net


def _sample(module, net, obs, generator, hparams, **kwargs) -> torch.Tensor:
    # Deterministic read-outs ask for z = 0 only where the sampler has a noise choice.
    return module.sample(net, obs, 1, generator=generator, **hparams, **kwargs)


def measure(label: str, config: Config = Config(), seed: int = 0, unimodal: bool = True) -> dict:
    """Train one row of ``RUNS`` (or ``SHORTCUT_RUNS``, or any objective ``objectives.get``
    resolves, with its defaults) on both toys (``unimodal=False``: on the
    bimodal one only, ``unimodal_err`` NaN) and return its measurements."""
    tables = RUNS + SHORTCUT_RUNS
    _, name, hparams = next((r for r in tables if r[0] == label), (label, label, {}))
    module = objectives.get(name)
    data_gen = torch.Generator().manual_seed(seed)
    grid = torch.tensor(GRID)[:, None]
    mean = MIXTURE_SLOPE * grid
    zero = {"noise": "zero"} if "zero" in module.NOISE_MODES else {}

    net = _trained(name, hparams, *bimodal_data(config.n_train, data_gen), config, seed)
    gen = torch.Generator().manual_seed(seed + 1)
    first = _sample(module, net, grid, gen, hparams, nfe=1, **zero)
    full = _sample(module, net, grid, gen, hparams, **zero)
    many = grid.repeat_interleave(config.n_samples, dim=0)
    draws = _sample(module, net, many, gen, hparams).view(len(GRID), config.n_samples)
    frac_plus = (draws > 0.5).float().mean(dim=1)
    z_std = float("nan")
    if "gaussian" in module.NOISE_MODES:
        noisy = _sample(module, net, many, gen, hparams, noise="gaussian")
        z_std = noisy.view(len(GRID), config.n_samples).std(dim=1).mean().item()
    p_plus = (1 + MIXTURE_SLOPE * grid[:, 0]) / 2

    dense = torch.linspace(-1, 1, 101)[:, None].repeat(8, 1)
    picture = torch.cat([dense, _sample(module, net, dense, gen, hparams)], dim=1)

    uni_err = float("nan")
    if unimodal:
        net = _trained(name, hparams, *unimodal_data(config.n_train, data_gen), config, seed)
        uni = _sample(module, net, many, gen, hparams).view(len(GRID), config.n_samples)
        uni_err = (uni.mean(dim=1) - torch.sin(2 * grid[:, 0])).abs().max().item()
    return {
        "objective": label,
        "first_pass_err": (first - mean).abs().max().item(),
        "full_err": (full - mean).abs().max().item(),
        "full_at_0.6": full[-1, 0].item(),
        "frac_plus_err": (frac_plus - p_plus).abs().max().item(),
        "frac_plus_at_0.6": frac_plus[-1].item(),
        "frac_between": (draws.abs() < 0.5).float().mean().item(),
        "sample_std": draws.std(dim=1).mean().item(),
        "z_std": z_std,
        "unimodal_err": uni_err,
        "samples": picture,
    }


def plot(rows: list[dict], path: Path) -> None:
    """One panel per row: the default sampler's output on the bimodal toy, over its modes."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    n_rows = math.ceil(len(rows) / 5)
    fig, axes = plt.subplots(n_rows, 5, figsize=(15, 8 * n_rows / 3), sharex=True, sharey=True)
    for ax in axes.flat[len(rows) :]:
        ax.axis("off")
    for ax, row in zip(axes.flat, rows, strict=False):
        ax.axhline(1, c="lightgray", lw=3)
        ax.axhline(-1, c="lightgray", lw=3)
        ax.plot([-1, 1], [-MIXTURE_SLOPE, MIXTURE_SLOPE], "k--", lw=1)
        o, a = row["samples"].T
        ax.scatter(o, a, s=2, alpha=0.4, c="C0" if row["sample_std"] == 0 else "C3")
        ax.set_title(row["objective"], fontsize=9)
        ax.set_ylim(-1.6, 1.6)
    fig.suptitle(
        "Default inference on a bimodal a|o (gray: the modes a = ±1; dashed: E[a|o]; "
        "blue: deterministic, red: stochastic)"
    )
    fig.supxlabel("o")
    fig.supylabel("a")
    fig.tight_layout()
    files.save_figure(fig, path, dpi=80)
    plt.close(fig)


def main(argv: list[str] | None = None) -> None:
    parser = argparse.ArgumentParser(
        prog="python -m toyexp.population",
        description="Population optima of every objective on a bimodal and a unimodal 1-D toy "
        "(claims T1-T4). Prints a table and writes population.csv, population.png "
        "and population_run.txt (the command, seed, commit and machine).",
    )
    parser.add_argument("--seed", type=cli.SEED, default=0, help="seed for data, init and noise")
    parser.add_argument(
        "--out",
        type=Path,
        default=Path("outputs/toyexp"),
        help="output dir (default outputs/toyexp; the committed results: --out toyexp/results)",
    )
    parser.add_argument(
        "--objectives",
        nargs="+",
        type=objectives.argument,
        default=None,
        help="measure these objectives (a file added to toyexp/gcp/objectives/, or a dotted module "
        "path) beside regression, flow and MIP; writes population_custom.csv and .png",
    )
    parser.add_argument(
        "--shortcuts",
        action="store_true",
        help="the few-step shortcut policies (CTM, LMD, MeanFlow) beside flow and MIP, at lr "
        "1e-3 (claim S1); writes population_shortcuts.csv and .png",
    )
    parser.add_argument(
        "--rows",
        nargs="+",
        choices=[label for label, _, _ in RUNS + SHORTCUT_RUNS],
        default=None,
        metavar="LABEL",
        help="only these rows of the table (each row trains and samples with its own seeded "
        "generators, so a row is the same alone or beside the others)",
    )
    args = parser.parse_args(argv)
    torch.set_num_threads(1)  # tiny networks: one thread is fastest and never oversubscribes
    start = time.time()
    runs, config = (SHORTCUT_RUNS, SHORTCUT_CONFIG) if args.shortcuts else (RUNS, Config())
    stem = "population_shortcuts" if args.shortcuts else "population"
    if args.objectives:
        runs = [(n, n, {}) for n in dict.fromkeys(["regression", "flow", "mip", *args.objectives])]
        stem = "population_custom"
    if args.rows:
        runs = [run for run in runs if run[0] in args.rows]
        if not runs:
            parser.error(f"--rows: none of {' '.join(args.rows)} is a row of {stem}.csv")
    rows = [measure(label, config, args.seed) for label, _, _ in tqdm(runs, desc="objectives")]
    args.out.mkdir(parents=True, exist_ok=True)
    path = args.out / f"{stem}.csv"
    keys = [k for k in rows[0] if k != "samples"]
    with files.atomic(path, "w", newline="") as f:
        writer = csv.writer(f)
        writer.writerow(keys)
        for row in rows:
            writer.writerow([row["objective"], *(f"{row[k]:.4f}" for k in keys[1:])])
    plot(rows, args.out / f"{stem}.png")
    command = ["python", "-m", "toyexp.population", *(sys.argv[1:] if argv is None else argv)]
    records.write_run_txt(args.out, command, f"seed {args.seed}", name=f"{stem}_run.txt")
    print(" ".join(f"{k:>16s}" if i else f"{k:30s}" for i, k in enumerate(keys)))
    for r in rows:
        print(" ".join(f"{r[k]:16.3f}" if i else f"{r[k]:30s}" for i, k in enumerate(keys)))
    print(f"config: {asdict(config)}, seed {args.seed}")
    print(f"wrote {path} in {time.time() - start:.0f}s")


if __name__ == "__main__":
    main()
