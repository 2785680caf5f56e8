"""Figures of ``python -m theory`` (and of the notebooks), drawn from the data the checks return."""

from __future__ import annotations

import matplotlib.pyplot as plt
import numpy as np
from matplotlib.figure import Figure

from theory.lipschitz_bound import contraction_rate, time_weight

BOUND_LABELS = {
    "time_weighted_ratio": "time-weighted bound (thm:lipschitz)",
    "holder_ratio": "t = 1 form sqrt(1+1/k) int ||E||",
    "informal_ratio": "informal L sqrt(1+1/k)",
}


def tightness(tight_rows: list[dict[str, object]], scalar: dict[str, np.ndarray]) -> Figure:
    """Bound / true ||d/do Phi_{0,1}|| against kappa: grid families (left), scalar asymptotics."""
    fig, axes = plt.subplots(1, 2, figsize=(11, 4.2))
    rows = [r for r in tight_rows if r["norm"] == "op"]
    families = ("scalar/linear/constant", "vector/sin/anisotropic", "vector/sin/o-dependent")
    styles = {"time_weighted_ratio": "-", "holder_ratio": "--", "informal_ratio": ":"}
    colors = dict(zip(families, ("C0", "C1", "C2"), strict=True))
    for fam in families:
        sel = [r for r in rows if r["target"] == fam]
        kappas = sorted({r["kappa"] for r in sel})
        for key, ls in styles.items():
            med = [np.median([r[key] for r in sel if r["kappa"] == k]) for k in kappas]
            axes[0].plot(kappas, med, ls, color=colors[fam], marker="o", ms=3)
    for fam in families:
        axes[0].plot([], [], color=colors[fam], label=fam)
    for key, ls in styles.items():
        axes[0].plot([], [], ls, color="gray", label=BOUND_LABELS[key])
    axes[0].set(
        xscale="log", yscale="log", xlabel="kappa = 1/lambda_max(Sigma)", ylabel="bound / true"
    )
    axes[0].set_title("Gaussian targets (median over z)")
    axes[0].axhline(1, color="k", lw=0.6)
    axes[0].legend(fontsize=7)
    for key, ls in styles.items():
        axes[1].plot(scalar["kappa"], scalar[key], ls, color="C0", label=BOUND_LABELS[key])
    k = scalar["kappa"]
    axes[1].plot(k, np.sqrt(k) / 2, color="gray", lw=0.8, label="sqrt(kappa)/2")
    axes[1].set(
        xscale="log",
        yscale="log",
        xlabel="kappa (variance 1/kappa -> 0 to the right)",
        ylabel="bound / true",
    )
    axes[1].set_title("scalar N(mu(o), 1/kappa): exact quadrature")
    axes[1].legend(fontsize=7)
    fig.tight_layout()
    return fig


def contractivity(curves: dict[str, np.ndarray]) -> Figure:
    """The one-sided bound holds with equality; the operator norm exceeds it; the false lemma.

    Shows kappa = 1 and the grid's kappa nearest to 10.
    """
    fig, axes = plt.subplots(1, 2, figsize=(11, 4.2))
    t = curves["t"]
    grid = np.unique(curves["kappa"])
    others = grid[grid != 1.0]
    kappas = [1.0, float(others[np.argmin(np.abs(np.log(others / 10.0)))])]
    for i, k in enumerate(kappas):
        b = int(np.argmin(np.abs(curves["kappa"] - k)))
        c = f"C{i}"
        axes[0].plot(
            t, curves["f"][:, b], color=c, lw=2.5, alpha=0.4, label=f"f(kappa,t), kappa={k:g}"
        )
        axes[0].plot(
            t, curves["log_norm"][:, b], "--", color=c, label="lambda_max(A_t) = mu_2(A_t)"
        )
        axes[0].plot(t, curves["op_norm"][:, b], ":", color=c, label="||A_t||_op")
        h = t[1] - t[0]
        int_op = np.concatenate(
            [[0], np.cumsum((curves["op_norm"][1:, b] + curves["op_norm"][:-1, b]) / 2 * h)]
        )
        axes[1].plot(t, int_op, ":", color=c, label=f"int_0^t ||A||_op, kappa={k:g}")
        axes[1].plot(t, np.log(time_weight(k, 0.0, t)), color=c, label="log sqrt((k(1-t)^2+t^2)/k)")
    axes[0].axhline(0, color="k", lw=0.5)
    axes[0].set(xlabel="t", title="anisotropic Gaussian: contraction rate", ylim=(-4, 4))
    axes[0].legend(fontsize=7)
    axes[1].axhline(0, color="k", lw=0.5)
    axes[1].set(xlabel="t", title="lemma:avg velocity bound (s = 0): LHS > RHS")
    axes[1].legend(fontsize=7)
    fig.tight_layout()
    return fig


def contraction_rate_curves(kappas: tuple[float, ...] = (0.1, 1.0, 10.0)) -> Figure:
    """f(kappa, t) for a few kappa (used by the notebook)."""
    fig, ax = plt.subplots(figsize=(5.5, 3.6))
    t = np.linspace(0, 1, 401)
    for k in kappas:
        ax.plot(t, contraction_rate(k, t), label=f"kappa={k:g}")
    ax.axhline(0, color="k", lw=0.5)
    ax.set(xlabel="t", ylabel="f(kappa, t)")
    ax.legend()
    fig.tight_layout()
    return fig


def bimodal(data: dict[str, np.ndarray]) -> Figure:
    """Outside log-concavity: the exact flow map against o, and |dPhi/do| against int |db*/do|."""
    fig, axes = plt.subplots(1, 2, figsize=(11, 4.2))
    for zz, curve in zip(data["z_show"], data["maps"], strict=True):
        axes[0].plot(data["o_grid"], curve, label=f"z = {zz:g}")
    axes[0].set(
        xlabel="o", ylabel="Phi_{0,1}(z, o)", title="bimodal a|o: weights sigmoid(1.5 o), modes +-1"
    )
    axes[0].legend(fontsize=7)
    axes[1].semilogy(data["z"], data["dphi_do"], label="|d/do Phi_{0,1}(z, o=0)|")
    axes[1].semilogy(data["z"], data["int_e"], label="int_0^1 |d/do b*_s| ds (along the path)")
    axes[1].axhline(data["sup_field"], color="gray", ls=":", label="sup_{t,x} |d/do b*|")
    axes[1].set(xlabel="z", title="the map is sharper than its field near the split")
    axes[1].legend(fontsize=7)
    fig.tight_layout()
    return fig


def shrink_factor(
    curves: dict[str, np.ndarray], params: dict[str, float], threshold: float = 1.0
) -> Figure:
    """Composed shrink factor Phi_ii/s_i against s_i, with a projection's factor for contrast."""
    fig, ax = plt.subplots(figsize=(6.5, 4.2))
    s = curves["s"]
    for i, key in enumerate(k for k in curves if k.startswith("paper")):
        lam = key.split("=")[1]
        ax.plot(s, curves[key], color=f"C{i}", label=f"paper's surrogate, lambda1={lam}")
        ax.plot(
            s,
            curves[f"faithful lambda1={lam}"],
            "--",
            color=f"C{i}",
            label=f"MIP-faithful 1st pass, lambda1={lam}",
        )
    ax.step(
        s,
        (s >= threshold).astype(float),
        where="post",
        color="k",
        lw=1,
        label=f"projection (keep s_i >= {threshold:g})",
    )
    ax.set(xlabel="s_i (singular value of Theta*)", ylabel="Phi_ii / s_i", ylim=(-0.05, 1.1))
    ax.set_title(", ".join(f"{k}={v:g}" for k, v in params.items()), fontsize=9)
    ax.legend(fontsize=7)
    fig.tight_layout()
    return fig


def off_subspace(demo: dict[str, np.ndarray]) -> Figure:
    """Where the second pass sends a first-pass error delta, in the action plane (M = e1 axis)."""
    fig, ax = plt.subplots(figsize=(5.5, 4.2))
    ax.axhline(0, color="k", lw=2, alpha=0.3, label="manifold M = span(e1)")
    ax.annotate("", xy=demo["delta"], xytext=(0, 0), arrowprops={"arrowstyle": "->", "color": "k"})
    ax.plot(*demo["delta"], "ko", label="first-pass error delta")
    markers = {"isotropic noise": "C0", "noise along M": "C1", "projection onto M": "C2"}
    for key, c in markers.items():
        ax.plot(*demo[key], "o", color=c, ms=8, label=f"after: {key}")
        ax.annotate(
            "", xy=demo[key], xytext=demo["delta"], arrowprops={"arrowstyle": "->", "color": c}
        )
    ax.set(xlabel="along M", ylabel="off M", xlim=(-0.1, 0.8), ylim=(-0.1, 0.9), aspect="equal")
    ax.set_title("second pass: c1 C2 delta (clean output at the origin)", fontsize=9)
    ax.legend(fontsize=7, loc="upper left")
    fig.tight_layout()
    return fig


def monte_carlo(rows: list[object]) -> Figure:
    """Max entry error of the sample ridge fits against n, with the n^-1/2 slope."""
    fig, ax = plt.subplots(figsize=(5.5, 4.0))
    keys = sorted({(r.problem, r.penalty) for r in rows})
    for problem, penalty in keys:
        sel = [r for r in rows if r.problem == problem and r.penalty == penalty]
        ax.loglog(
            [r.n for r in sel],
            [r.max_abs_err for r in sel],
            "o-",
            label=f"{problem}, ridge on {penalty}",
        )
    n = np.array([min(r.n for r in rows), max(r.n for r in rows)], float)
    ax.loglog(
        n,
        0.5 * (n / n[0]) ** -0.5 * max(r.max_abs_err for r in rows if r.n == n[0]),
        "k:",
        label="n^-1/2",
    )
    ax.set(xlabel="n samples", ylabel="max |fitted - closed form|")
    ax.legend(fontsize=7)
    fig.tight_layout()
    return fig
