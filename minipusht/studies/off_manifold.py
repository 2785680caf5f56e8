"""Claims A1 and A2 (manifold adherence, Section 5.1): off-manifold norm and validation error.

    python -m minipusht off_manifold            # the shipped seed-0 policies
    python -m minipusht off_manifold --seeds 0 1 2 --out minipusht/results   # the committed results

``N_STATES`` demonstration steps drawn at random, ``N_PERTURB`` feasible
perturbations each (``probe.perturbed_histories``, eps ``EPS``): on every perturbed history
the predicted chunk's ``probe.off_manifold_norm`` against the chunks of the ``k`` nearest
training steps (normalised observations), for k in ``K_NEIGHBOURS`` (a 16 x 2 chunk has 32
dimensions; k + 1 >= 32 would make every norm vanish). Beside it, validation MSE on held-out
demonstrations and closed-loop success; flow at NFE 1, 3 and 9.

"""

from __future__ import annotations

import numpy as np
import torch

from minipusht import report
from minipusht.policies import probe, zoo
from minipusht.studies import Study, common

N_STATES, N_PERTURB, EPS = 100, 8, 0.1
K_NEIGHBOURS, K_HEADLINE = (2, 4, 8), 4
NFES = {"flow": (1, 3, 9)}
PAPER = {  # Tool-Hang, original data: (off-manifold L2, validation L2)
    "regression": (0.058, 0.073),
    "straight_flow": (0.061, 0.071),
    "residual_regression": (0.057, 0.062),
    "mip": (0.043, 0.069),
    "flow": (0.032, 0.074),
}


def needs(seed: int) -> list[zoo.Entry]:
    return [zoo.entry(o, seed) for o in zoo.P1_OBJECTIVES]


def run(*, seeds, jobs, episodes, out_dir, progress):
    out_dir = common.out_dir("off_manifold", out_dir)
    entries = [e for s in seeds for e in needs(s)]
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
            r = common.rollout(policy, episodes, nfe=nfe)
            row |= report.outcome(r, episodes)
            rows.append(row)
            print(row, flush=True)
    values = (*(f"off_manifold_k{k}" for k in K_NEIGHBOURS), "validation_mse", "success", "score")
    summary = report.mean_std(rows, ("method", "nfe"), values)
    for s in summary:
        paper = PAPER.get(s["method"]) if s["nfe"] in ("", 9) else None
        s["paper_off_manifold"], s["paper_validation"] = paper or ("", "")
    report.write_csv(out_dir / "off_manifold_runs.csv", rows)
    report.write_csv(out_dir / "off_manifold.csv", summary)
    report.write_csv(out_dir / "off_manifold_paired.csv", paired(rows))
    plot_off_manifold(summary, out_dir / "off_manifold.png")
    return rows


def label(row: dict) -> str:
    """``method`` or ``method NFE n``."""
    return row["method"] + (f" NFE {row['nfe']}" if str(row["nfe"]) != "" else "")


def paired(rows: list[dict]) -> list[dict]:
    """Paired by seed: every policy (flow at each NFE) minus MIP, the paper's closest but for
    flow, in the off-manifold norm at every k and the validation MSE (lower is better), and in
    score and success."""
    rows = [r | {"label": label(r)} for r in rows]
    values = (*(f"off_manifold_k{k}" for k in K_NEIGHBOURS), "validation_mse", "score", "success")
    out = []
    for value in values:
        lower = value not in ("score", "success")
        diffs = report.paired_differences(rows, "mip", value, by="label", lower_is_better=lower)
        out += [d | {"comparison": "minus MIP"} for d in diffs]
    return out


def plot_off_manifold(summary, path) -> None:
    """Bars of the off-manifold norm and validation MSE; the score (the paper's metric)
    against each. The paper's numbers are not drawn: its norm is on Tool-Hang's actions in its
    own units, not on our z-scored 16-step chunks (the CSV carries them beside ours)."""
    labels = [label(s) for s in summary]
    fig, axes = report.figure(1, 4, figsize=(15, 3.4))
    value = f"off_manifold_k{K_HEADLINE}"
    report.bars(axes[0], labels, summary, value)
    axes[0].set_title(f"off-manifold norm (k = {K_HEADLINE}, perturbed states)", fontsize=9)
    report.bars(axes[1], labels, summary, "validation_mse")
    axes[1].set_title("validation MSE (held-out demonstrations)", fontsize=9)
    for ax, x in ((axes[2], value), (axes[3], "validation_mse")):
        for s, name in zip(summary, labels, strict=True):
            ax.errorbar(
                s[f"{x}_mean"], s["score_mean"], s["score_std"], s[f"{x}_std"], fmt="o", ms=4
            )
            ax.annotate(name, (s[f"{x}_mean"], s["score_mean"]), fontsize=6)
        ax.set(xlabel=x.replace("_", " "), ylabel="closed-loop score (mean max)")
        ax.grid(alpha=0.3)
    axes[2].set_title("score against off-manifold norm", fontsize=9)
    axes[3].set_title("score against validation MSE", fontsize=9)
    report.save(fig, path)


STUDY = Study(
    name="off_manifold",
    summary="off-manifold norm, validation MSE",
    claims=("A1", "A2"),
    paper=PAPER,
    needs=needs,
    run=run,
)
