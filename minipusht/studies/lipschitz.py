"""Claim E3: flow is not more Lipschitz than regression (appendix algorithm "Lipschitz
Constant Estimation via Action Perturbation"; the paper's state Push-T: regression 0.90,
flow 0.45).

    python -m minipusht lipschitz                 # shipped seed-0 policies
    python -m minipusht lipschitz --seeds 0 1 2 --out minipusht/results   # the committed results

Per policy, on the ``N_STATES`` most ambiguous demonstration steps (``probe.critical_states``)
with ``N_PERTURB`` feasible perturbations each (``probe.perturbed_histories``, ``EPS`` in
normalised action units), everything in z-scored units of the training data:

- ``lipschitz_printed``: the algorithm as printed, ``max_i ||a_bar(o_i) - a_bar|| / ||eta_i||``
  with ``a_bar`` the expert's action. The numerator holds the imitation error at the nominal
  state as well as the policy's change, and the denominator is the action perturbation, not
  the change of observation it causes; so this is (error + sensitivity x gain) / ||eta||.
- ``lipschitz_obs``: the finite-difference constant ``max_i ||pi(o_i) - pi(o)|| / ||o_i - o||``.
- ``imitation_error``: ``||pi(o) - a_bar||`` at the nominal next state (what the printed
  version adds), and ``obs_gain``: mean ``||o_i - o|| / ||eta_i||`` (what it divides by).

Actions are the first of each predicted chunk (the demonstrated action is one step). The flow
policy samples with one z per state shared by the nominal and all perturbed observations
(common random numbers): otherwise the ratio would measure the spread of its samples.
Means over states; across seeds, mean ± sample std. Writes ``lipschitz_critical_states.csv``
(why each state is ambiguous, ``probe.describe_critical_states``) and
``lipschitz_paired.csv`` (flow and MIP minus regression at ``EPS``, paired by seed; lower is
smoother, so a negative difference whose interval excludes 0 is "better").
"""

from __future__ import annotations

import numpy as np
import torch

from minipusht import report
from minipusht.policies import probe, zoo
from minipusht.studies import Study, common

N_STATES, N_PERTURB, EPS = 100, 64, 0.1
EPSILONS = (0.03, 0.1, 0.3)  # the printed ratio depends on the scale; EPS is the headline
METHODS = zoo.CORE
PAPER = {"regression": 0.90, "flow": 0.45}  # state Push-T, averaged over three architectures


def needs(seed: int) -> list[zoo.Entry]:
    return [zoo.entry(o, seed) for o in METHODS]


def printed_constant(expert: np.ndarray, a_pert: np.ndarray, eta: np.ndarray) -> float:
    """As printed: mean over states of ``max_i ||a_pert[s, i] - expert[s]|| / ||eta[s, i]||``.

    ``expert (S, A)``, ``a_pert (S, P, A)``, ``eta (S, P, A')``, normalised units."""
    ratio = np.linalg.norm(a_pert - expert[:, None], axis=-1) / np.linalg.norm(eta, axis=-1)
    return float(ratio.max(1).mean())


def finite_difference_constant(
    a_nominal: np.ndarray, a_pert: np.ndarray, o_nominal: np.ndarray, o_pert: np.ndarray
) -> float:
    """Mean over states s of ``max_i ||a_pert[s, i] - a_nominal[s]||`` over
    ``||o_pert[s, i] - o_nominal[s]||``: the finite-difference Lipschitz constant.

    ``a_nominal (S, A)``, ``a_pert (S, P, A)``, ``o_nominal (S, D)``, ``o_pert (S, P, D)``."""
    d_obs = np.linalg.norm(o_pert - o_nominal[:, None], axis=-1)
    d_act = np.linalg.norm(a_pert - a_nominal[:, None], axis=-1)
    return float((d_act / np.maximum(d_obs, 1e-9)).max(1).mean())


def measure(policy, demos: probe.Demos, probes: dict, seed: int = 0) -> dict[str, float]:
    """The four figures above for one policy (``probes`` from ``perturbed_histories``)."""
    act_z = probe.ZScore(demos.act_z.mean[-1], demos.act_z.std[-1])
    n_perturb = probes["perturbed"].shape[1]

    def first_action(histories):  # the same z per state in every call
        generator = torch.Generator().manual_seed(seed)
        return act_z(policy.predict(histories, generator=generator)[:, 0])

    a_nominal = first_action(probes["nominal"])
    a_pert = np.stack([first_action(probes["perturbed"][:, i]) for i in range(n_perturb)], 1)
    o_nominal = demos.encode_histories(probes["nominal"])
    o_pert = demos.encode_histories(probes["perturbed"])
    expert = act_z(probes["action"])
    d_obs = np.linalg.norm(o_pert - o_nominal[:, None], axis=-1)
    return {
        "lipschitz_printed": printed_constant(expert, a_pert, probes["eta"]),
        "lipschitz_obs": finite_difference_constant(a_nominal, a_pert, o_nominal, o_pert),
        "imitation_error": float(np.linalg.norm(a_nominal - expert, axis=-1).mean()),
        "obs_gain": float((d_obs / np.linalg.norm(probes["eta"], axis=-1)).mean()),
    }


def run(*, seeds, jobs, out_dir, progress) -> list:
    """Every figure per (method, seed, eps) (no closed loop here: the study takes no episodes)."""
    out_dir = common.out_dir("lipschitz", out_dir)
    entries = [e for s in seeds for e in needs(s)]
    zoo.prepare(entries, jobs, progress)
    demos = probe.Demos.of(entries[0].dataset)
    index, ambiguity = probe.critical_states(demos, N_STATES)
    report.write_csv(out_dir / "lipschitz_critical_states.csv",
                     probe.describe_critical_states(demos, index))  # fmt: skip
    probes = {eps: probe.perturbed_histories(demos, index, N_PERTURB, eps) for eps in EPSILONS}
    rows = []
    for e in entries:
        policy = zoo.load(e)
        for eps in EPSILONS:
            row = {"method": e.config.objective, "seed": e.seed, "eps": eps}
            row |= {k: round(v, 4) for k, v in measure(policy, demos, probes[eps]).items()}
            rows.append(row)
            print(row, flush=True)
    values = ("lipschitz_printed", "lipschitz_obs", "imitation_error", "obs_gain")
    summary = report.mean_std(rows, ("method", "eps"), values)
    for s in summary:
        s["paper"] = PAPER.get(s["method"], "")
    report.write_csv(out_dir / "lipschitz_runs.csv", rows)
    report.write_csv(out_dir / "lipschitz.csv", summary)
    at_eps = [r for r in rows if r["eps"] == EPS]
    paired = [d | {"eps": EPS} for value in ("lipschitz_obs", "lipschitz_printed")
              for d in report.paired_differences(at_eps, "regression", value, by="method",
                                                 lower_is_better=True)]  # fmt: skip
    report.write_csv(out_dir / "lipschitz_paired.csv", paired)
    plot(rows, summary, float(np.mean(ambiguity)), out_dir / "lipschitz.png")
    return rows


def plot(rows, summary, ambiguity: float, path) -> None:
    by_eps = summary
    rows = [r for r in rows if r["eps"] == EPS]
    summary = [s for s in summary if s["eps"] == EPS]
    labels = [s["method"] for s in summary]
    fig, axes = report.figure(1, 4, figsize=(14, 3.4))
    titles = {
        "lipschitz_printed": "as printed: max ||a(o_i) - a*|| / ||eta||",
        "lipschitz_obs": "by observation: max ||a(o_i) - a(o)|| / ||o_i - o||",
        "imitation_error": "imitation error ||a(o) - a*|| (nominal)",
    }
    for ax, (value, title) in zip(axes, titles.items(), strict=False):
        report.bars(ax, labels, summary, value, rows, "method")
        ax.set_title(title, fontsize=8)
    for i, name in enumerate(labels):
        if name in PAPER:
            axes[0].plot(i, PAPER[name], "r_", ms=18, mew=2)
    axes[0].plot([], [], "r_", ms=10, mew=2, label="paper (its Push-T)")
    axes[0].legend(fontsize=7)
    for name in labels:
        mine = [s for s in by_eps if s["method"] == name]
        eps = [s["eps"] for s in mine]
        for value, style in (("lipschitz_printed", "-o"), ("lipschitz_obs", "--s")):
            axes[3].errorbar(
                eps,
                [s[f"{value}_mean"] for s in mine],
                [s[f"{value}_std"] for s in mine],
                fmt=style,
                ms=3,
                capsize=2,
                label=f"{name} {value.split('_')[1]}",
            )
    axes[3].set(xscale="log", yscale="log", xlabel="eps (normalised action units)")
    axes[3].set_title("both estimates against the perturbation scale", fontsize=8)
    axes[3].legend(fontsize=6)
    fig.suptitle(
        f"Policy Lipschitz constants, {N_STATES} critical states (mean ambiguity {ambiguity:.2f}) "
        f"x {N_PERTURB} action perturbations; bars at eps = {EPS} (normalised units)",
        fontsize=9,
    )
    report.save(fig, path)


STUDY = Study(
    name="lipschitz",
    summary="policy Lipschitz constants at critical states",
    claims=("E3",),
    paper=PAPER,
    needs=needs,
    run=run,
    episodes=None,
)
