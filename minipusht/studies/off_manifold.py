"""Claims A1, A2 (manifold adherence, Section 5.1) and A4 (noise stabilises iteration, 5.2).

    python -m minipusht off_manifold            # A1/A2 on the shipped seed-0 policies
    python -m minipusht stabilise               # A4: RR vs MIP vs TSD
    python -m minipusht off_manifold --seeds 0 1 2

**off_manifold.** ``N_STATES`` demonstration steps drawn at random, ``N_PERTURB`` feasible
perturbations each (``probe.perturbed_histories``, eps ``EPS``): on every perturbed history
the predicted chunk's ``probe.off_manifold_norm`` against the chunks of the ``k`` nearest
training steps (normalised observations), for k in ``K_NEIGHBOURS`` (a 16 x 2 chunk has 32
dimensions; k + 1 >= 32 would make every norm vanish). Beside it, validation MSE on held-out
demonstrations and closed-loop success; flow at NFE 1, 3 and 9.

**stabilise.** The second pass of the two-pass objectives fed a first pass perturbed by
``delta * xi`` (``xi ~ N(0, I)`` in the network's action units, where MIP's training noise
(1 - t*) z has std 0.1): the error of the second pass on validation demonstrations beside the
error of its perturbed input, and closed-loop success with the perturbation at every call.
RR never saw anything but t* a during training; MIP saw t* a + 0.1 z; TSD feeds its own noise
at inference as well.
"""

from __future__ import annotations

import numpy as np
import torch

from minipusht import probe, report, zoo
from minipusht.train_eval import evaluate

N_STATES, N_PERTURB, EPS = 100, 8, 0.1
K_NEIGHBOURS, K_HEADLINE = (2, 4, 8), 4
NFES = {"flow": (1, 3, 9)}
PAPER_A1 = {  # Tool-Hang, original data: (off-manifold L2, validation L2)
    "regression": (0.058, 0.073),
    "straight_flow": (0.061, 0.071),
    "residual_regression": (0.057, 0.062),
    "mip": (0.043, 0.069),
    "flow": (0.032, 0.074),
}


def off_manifold(seeds=(0,), jobs=1, episodes=100, out_dir=report.RESULTS_DIR, progress=True):
    entries = zoo.needs("off_manifold", tuple(seeds))
    zoo.prepare(entries, jobs, progress)
    demos = probe.Demos.of(entries[0].dataset)
    val = probe.validation_demos(demos)
    index = np.random.default_rng(0).choice(len(demos.obs), N_STATES, replace=False)
    probes = probe.perturbed_histories(demos, index, N_PERTURB, EPS)
    histories = probes["perturbed"].reshape(-1, *probes["perturbed"].shape[2:])
    neighbours = probe.nearest(demos.obs, demos.encode_histories(histories), max(K_NEIGHBOURS))
    rows = []
    for e in entries:
        policy = zoo.load(e)
        for nfe in NFES.get(e.config.objective, (None,)):
            generator = torch.Generator().manual_seed(e.seed)
            pred = demos.encode_chunks(policy.predict(histories, nfe=nfe, generator=generator))
            row = {"method": e.config.objective, "nfe": nfe or "", "seed": e.seed}
            for k in K_NEIGHBOURS:
                norm = probe.off_manifold_norm(pred, demos.chunks[neighbours[:, :k]])
                row[f"off_manifold_k{k}"] = round(float(norm.mean()), 4)
            row["validation_mse"] = round(probe.validation_mse(policy, val, nfe=nfe), 4)
            r = evaluate(policy, episodes, seed=0, nfe=nfe, progress=False)
            row |= report.outcome(r, episodes)
            rows.append(row)
            print(row, flush=True)
    values = (*(f"off_manifold_k{k}" for k in K_NEIGHBOURS), "validation_mse", "success", "score")
    summary = report.mean_std(rows, ("method", "nfe"), values)
    for s in summary:
        paper = PAPER_A1.get(s["method"]) if s["nfe"] in ("", 9) else None
        s["paper_off_manifold"], s["paper_validation"] = paper or ("", "")
    report.write_csv(out_dir / "off_manifold_runs.csv", rows)
    report.write_csv(out_dir / "off_manifold.csv", summary)
    plot_off_manifold(summary, out_dir / "off_manifold.png")
    return rows


def plot_off_manifold(summary, path) -> None:
    labels = [s["method"] + (f" NFE {s['nfe']}" if s["nfe"] != "" else "") for s in summary]
    fig, axes = report.figure(1, 4, figsize=(15, 3.4))
    value = f"off_manifold_k{K_HEADLINE}"
    report.bars(axes[0], labels, summary, value)
    axes[0].set_title(f"off-manifold norm (k = {K_HEADLINE}, perturbed states)", fontsize=9)
    report.bars(axes[1], labels, summary, "validation_mse")
    axes[1].set_title("validation MSE (held-out demonstrations)", fontsize=9)
    for ax, x in ((axes[2], value), (axes[3], "validation_mse")):
        for s, label in zip(summary, labels, strict=True):
            ax.errorbar(
                s[f"{x}_mean"], s["success_mean"], s["success_std"], s[f"{x}_std"], fmt="o", ms=4
            )
            ax.annotate(label, (s[f"{x}_mean"], s["success_mean"]), fontsize=6)
        ax.set(xlabel=x.replace("_", " "), ylabel="closed-loop success")
        ax.grid(alpha=0.3)
    axes[2].set_title("success against off-manifold norm", fontsize=9)
    axes[3].set_title("success against validation MSE", fontsize=9)
    report.save(fig, path)


# ----------------------------------------------------------------------------- A4
DELTAS = (0.0, 0.05, 0.1, 0.2, 0.5, 1.0)
TWO_PASS = ("residual_regression", "mip", "tsd")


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
    """A two-pass policy whose first pass is perturbed by ``delta`` at every call."""

    def __init__(self, policy, delta: float):
        self.policy, self.config, self.delta = policy, policy.config, delta

    @torch.no_grad()
    def predict(self, history, *, nfe=None, noise=None, generator=None):
        obs = self.policy.encode_history(history)
        _, second = two_pass(self.policy, obs, self.delta, generator or torch.Generator())
        return self.policy.decode_chunks(second, history)


@torch.no_grad()
def stabilise(seeds=(0,), jobs=1, episodes=100, out_dir=report.RESULTS_DIR, progress=True):
    entries = zoo.needs("stabilise", tuple(seeds))
    zoo.prepare(entries, jobs, progress)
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
            r = evaluate(PerturbedFirstPass(policy, delta), episodes, seed=0, progress=False)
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
    summary = report.mean_std(
        rows, ("method", "delta"), ("first_pass_mse", "second_pass_mse", "success", "score")
    )
    report.write_csv(out_dir / "stabilise_runs.csv", rows)
    report.write_csv(out_dir / "stabilise.csv", summary)
    fig, axes = report.figure(1, 3, figsize=(12, 3.4))
    for method in TWO_PASS:
        mine = [s for s in summary if s["method"] == method]
        d = [max(s["delta"], 0.02) for s in mine]  # delta = 0 drawn at the left edge
        for ax, value in zip(axes, ("second_pass_mse", "success", "score"), strict=True):
            line = ax.errorbar(
                d,
                [s[f"{value}_mean"] for s in mine],
                [s[f"{value}_std"] for s in mine],
                fmt="-o",
                ms=3,
                capsize=2,
                label=method,
            )
            if value == "second_pass_mse":
                ax.plot(d, [s["first_pass_mse_mean"] for s in mine], ":", color=line[0].get_color())
    for ax, title in zip(
        axes,
        (
            "MSE on validation demos (dotted: perturbed input)",
            "closed-loop success",
            "mean max score",
        ),
        strict=True,
    ):
        ax.set(xscale="log", xlabel="first-pass perturbation delta (0 drawn at 0.02)")
        ax.set_title(title, fontsize=9)
        ax.grid(alpha=0.3)
    axes[1].legend(fontsize=7)
    axes[0].set_yscale("log")
    report.save(fig, out_dir / "stabilise.png")
    return rows
