"""Claim A4 (Section 5.2): noise in training stabilises iteration; RR vs MIP vs TSD.

    python -m minipusht stabilise
    python -m minipusht stabilise --seeds 0 1 2 --out minipusht/results   # the committed results

The second pass of the two-pass objectives fed a first pass perturbed by
``delta * xi`` (``xi ~ N(0, I)`` in the network's action units, where MIP's training noise
(1 - t*) z has std 0.1): the error of the second pass on validation demonstrations beside the
error of its perturbed input, and closed-loop success with the perturbation at every call.
RR never saw anything but t* a during training; MIP saw t* a + 0.1 z; TSD feeds its own noise
at inference as well. ``stabilise_paired.csv``: MIP and TSD minus RR at each delta (score and
second-pass MSE), paired by seed.
"""

from __future__ import annotations

import numpy as np
import torch

from minipusht import report
from minipusht.policies import probe, zoo
from minipusht.policies.chunk import ChunkPolicy
from minipusht.studies import Study, common

PAPER = {}  # qualitative: RR's second pass is brittle to first-pass errors, MIP's corrects them

DELTAS = (0.0, 0.05, 0.1, 0.2, 0.5, 1.0)
TWO_PASS = ("residual_regression", "mip", "tsd")


def needs(seed: int) -> list[zoo.Entry]:
    return [zoo.entry(o, seed) for o in TWO_PASS]


@torch.no_grad()
def two_pass(policy, obs: torch.Tensor, delta: float, generator: torch.Generator):
    """(perturbed first pass, second pass) in network units for RR (main), MIP and TSD (main).

    Each objective's own ``sample`` (default options) with its ``perturb`` hook adding
    ``delta * xi`` to the first pass; ``xi`` is drawn from ``generator`` after the sampler's own
    draws (TSD's z), so at ``delta = 0`` the second pass is the objective's plain sample.
    """
    name = policy.config.objective
    if name not in TWO_PASS or policy.config.variant not in (None, "main"):
        raise ValueError(f"two_pass needs one of {', '.join(TWO_PASS)} (main variant)")
    perturbed = []

    def perturb(first: torch.Tensor) -> torch.Tensor:
        perturbed.append(first + delta * torch.randn(first.shape, generator=generator))
        return perturbed[0]

    second = policy.objective.sample(
        policy.net,
        obs,
        (policy.config.horizon, 2),
        generator=generator,
        perturb=perturb,
        **policy.config.objective_kwargs(),
    )
    return perturbed[0], second


class PerturbedFirstPass:
    """A two-pass policy whose first pass is perturbed by ``delta`` at every call (a
    ``policies.Policy``)."""

    def __init__(self, policy: ChunkPolicy, delta: float):
        self.policy, self.delta = policy, delta
        self.n_obs, self.horizon, self.name = policy.n_obs, policy.horizon, policy.name

    @torch.no_grad()
    def predict(self, history, *, nfe=None, noise=None, generator=None):
        obs = self.policy.encode_history(history)
        _, second = two_pass(self.policy, obs, self.delta, generator or torch.Generator())
        return self.policy.decode_chunks(second, history)


def run(*, seeds, jobs, episodes, out_dir, progress):
    out_dir = common.out_dir("stabilise", out_dir)
    entries = [e for s in seeds for e in needs(s)]
    zoo.prepare(entries, jobs, progress)  # outside no_grad: what is missing trains here
    with torch.no_grad():
        rows = _measure(entries, episodes)
    summary = report.mean_std(
        rows, ("method", "delta"), ("first_pass_mse", "second_pass_mse", "success", "score")
    )
    report.write_csv(out_dir / "stabilise_runs.csv", rows)
    report.write_csv(out_dir / "stabilise.csv", summary)
    report.write_csv(out_dir / "stabilise_paired.csv", paired(rows))
    fig, axes = report.figure(1, 3, figsize=(12, 3.4))
    shaded = False
    for method in TWO_PASS:
        mine = [s for s in summary if s["method"] == method]
        d = [max(s["delta"], 0.02) for s in mine]  # delta = 0 drawn at the left edge
        for ax, value in zip(axes, ("second_pass_mse", "score", "success"), strict=True):
            line = ax.errorbar(
                d,
                [s[f"{value}_mean"] for s in mine],
                [s[f"{value}_std"] for s in mine],
                fmt="-o",
                ms=3,
                capsize=2,
                label=method,
            )
            color = line[0].get_color()
            if value == "second_pass_mse":
                ax.plot(d, [s["first_pass_mse_mean"] for s in mine], ":", color=color)
            else:
                shaded = report.interval_band(ax, d, mine, value, color) or shaded
    for ax, title in zip(
        axes,
        (
            "MSE on validation demos (dotted: perturbed input)",
            "mean max score (the paper's metric)",
            "closed-loop success",
        ),
        strict=True,
    ):
        ax.set(xscale="log", xlabel="first-pass perturbation delta (0 drawn at 0.02)")
        ax.set_title(title, fontsize=9)
        ax.grid(alpha=0.3)
    if shaded:
        report.interval_legend_entry(axes[1])
    axes[1].legend(fontsize=7)
    axes[0].set_yscale("log")
    report.save(fig, out_dir / "stabilise.png")
    return rows


def _measure(entries, episodes) -> list[dict]:
    """One row per (entry, delta): offline first- and second-pass MSE on the validation demos
    and the closed loop with the first pass perturbed."""
    val = probe.validation_demos(probe.Demos.of(entries[0].dataset))
    histories = val.steps["histories"]
    rows = []
    for e in entries:
        policy = zoo.load(e)
        obs = policy.encode_history(histories)
        for delta in DELTAS:
            generator = torch.Generator().manual_seed(e.seed)
            first, second = two_pass(policy, obs, delta, generator)
            err_in = np.mean(
                (val.encode_chunks(policy.decode_chunks(first, histories)) - val.chunks) ** 2
            )
            err_out = np.mean(
                (val.encode_chunks(policy.decode_chunks(second, histories)) - val.chunks) ** 2
            )
            r = common.rollout(PerturbedFirstPass(policy, delta), episodes)
            rows.append(
                {
                    "method": e.config.objective,
                    "delta": delta,
                    "seed": e.seed,
                    "first_pass_mse": round(float(err_in), 4),
                    "second_pass_mse": round(float(err_out), 4),
                    **report.outcome(r, episodes),
                }
            )
            print(rows[-1], flush=True)
    return rows


def paired(rows: list[dict]) -> list[dict]:
    """Paired by seed: MIP and TSD minus RR at each delta ("minus RR"), and each method at each
    delta minus itself unperturbed ("minus delta 0"), in score and second-pass MSE (lower is
    better)."""
    out = []
    for value in ("score", "second_pass_mse"):
        lower = value.endswith("mse")
        for delta in DELTAS:
            mine = [r for r in rows if r["delta"] == delta]
            diffs = report.paired_differences(
                mine, "residual_regression", value, by="method", lower_is_better=lower
            )
            out += [{"delta": delta} | d | {"comparison": "minus RR"} for d in diffs]
        for method in TWO_PASS:
            mine = [r | {"delta": str(r["delta"])} for r in rows if r["method"] == method]
            diffs = report.paired_differences(
                mine, str(DELTAS[0]), value, by="delta", lower_is_better=lower
            )
            out += [d | {"method": method, "comparison": "minus delta 0"} for d in diffs]
    return out


STUDY = Study(
    name="stabilise",
    summary="perturbed first pass, RR vs MIP vs TSD",
    claims=("A4",),
    paper=PAPER,
    needs=needs,
    run=run,
)
