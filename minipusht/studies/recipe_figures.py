"""The recipe search's summary files: its markdown table, ``recipe.csv``, the learning curves of
every knob (``recipe.png``) and the contenders against training seconds (``recipe_time.png``).
``python -m minipusht recipe`` writes them (``write_summary``)."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from minipusht import report
from minipusht.policies.training import flop_per_step
from minipusht.studies.recipe import (
    BUDGET_SECONDS,
    CONTENDERS,
    KNOBS,
    NFES,
    REFERENCE,
    _key,
    runs,
)

COLOURS = {"regression": "tab:blue", "flow": "tab:orange", "mip": "tab:green"}


def table(rows: list[dict]) -> str:
    """The final point of every run as a markdown table, base first, then knob by knob."""
    lines = [
        "| knob | setting | objective | score | success | steps | TFLOP | train s |",
        "|---|---|---|---|---|---|---|---|",
    ]
    for r in _final_points(_with_tflop(rows)):
        lines.append(
            f"| {r['knob']} | {r['setting']} | {r['objective']} | {float(r['score']):.3f} | "
            f"{float(r['success']):.2f} | {r['step']} | {float(r['tflop']):.1f} | "
            f"{float(r['train_seconds']):.0f} |"
        )
    return "\n".join(lines)


def _final_points(rows: list[dict]) -> list[dict]:
    """The last measured point of every run (and of every NFE read-out), in first-seen order."""
    final: dict[tuple, dict] = {}
    for r in rows:
        key = (*_key(r), str(r.get("nfe", "")))
        if key not in final or int(r["step"]) >= int(final[key]["step"]):
            final[key] = r
    return list(final.values())


def _with_tflop(rows: list[dict]) -> list[dict]:
    """Rows with their ``tflop`` (training compute so far) filled in where it is missing."""
    configs = {(r["knob"], r["setting"], r["objective"]): r["config"] for r in runs()}
    cost: dict[tuple, int] = {}
    out = []
    for r in rows:
        key = ("base", KNOBS["base"][0][0], r["objective"]) if r["knob"] == "nfe" else (
            r["knob"], r["setting"], r["objective"])  # fmt: skip
        if str(r.get("tflop", "")) == "" and key in configs:
            if key not in cost:
                cost[key] = flop_per_step(configs[key])
            r = r | {"tflop": round(int(r["step"]) * cost[key] / 1e12, 3)}
        out.append(r)
    return out


def write_summary(rows: list[dict], out_dir: Path) -> None:
    """``recipe.csv``: the final point of every run; ``recipe.png``: every learning curve;
    ``recipe_time.png``: the contenders against time, once every one of them has a curve point
    in ``rows`` (a figure with one of two contenders compares nothing)."""
    rows = _with_tflop(rows)
    report.write_csv(out_dir / "recipe.csv", _final_points(rows))
    plot(rows, out_dir / "recipe.png")
    found = {(r["knob"], r["setting"]) for r in rows}
    if all(contender in found for contender in CONTENDERS):
        plot_time(rows, out_dir / "recipe_time.png")


def _curve(rows: list[dict], knob: str, setting: str, objective: str) -> list[dict]:
    """The seed-0 learning-curve points of one run, in step order."""
    pts = [r for r in rows if (r["knob"], r["setting"], r["objective"]) ==
           (knob, setting, objective) and str(r["seed"]) == "0"]  # fmt: skip
    return sorted(pts, key=lambda r: int(r["step"]))


def plot_time(rows: list[dict], path: Path, source: dict | None = None) -> None:
    """The ``CONTENDERS``' learning curves against training seconds, beside the 10-minute
    budget and the 0.9 target: counted FLOP flatter the U-Net, which bfloat16 does not speed up
    as it does the MLP, so time is the axis that decides. ``source``: (knob, setting) -> the
    folder its runs come from, added to its label when the contenders come from two searches."""
    fig, ax = report.figure(figsize=(6.4, 4.2))
    styles = ("--", "-")
    for style, (knob, setting) in zip(styles, CONTENDERS, strict=True):
        for objective, colour in COLOURS.items():
            pts = _curve(rows, knob, setting, objective)
            if pts:
                x = [float(r["train_seconds"]) / 60 for r in pts]
                y = [float(r["score"]) for r in pts]
                ax.plot(x, y, color=colour, ls=style, marker="o", ms=3, lw=1.6)
        where = f" ({source[(knob, setting)]})" if source else ""
        ax.plot([], [], color="k", ls=style, label=setting + where)
    for objective, colour in COLOURS.items():
        ax.plot([], [], color=colour, lw=4, label=objective)
    ax.axvline(BUDGET_SECONDS / 60, color="grey", lw=1)
    ax.axhline(0.9, color="grey", lw=1, ls=":")
    ax.set(xlabel="training minutes per process, as measured (the run record says the load)",
           ylabel="score (mean max reward)", ylim=(0, 1.02), xlim=(0, None))  # fmt: skip
    ax.set_title("the recipe's contenders against time (seed 0, 100 episodes per point)",
                 fontsize=9)  # fmt: skip
    ax.legend(fontsize=7, loc="lower right")
    ax.grid(alpha=0.3)
    report.save(fig, path)


def plot(rows: list[dict], path: Path) -> None:
    """One panel per knob: score against training seconds, colour = objective, line style =
    setting; the base runs drawn thin and grey-dashed in every panel for reference."""
    knobs = [k for k in dict.fromkeys(r["knob"] for r in rows) if k not in ("base", "nfe")]
    ncols = 4
    nrows = max(1, -(-len(knobs) // ncols))
    fig, axes = report.figure(nrows, ncols, figsize=(4.2 * ncols, 3.9 * nrows), squeeze=False)
    colours = COLOURS
    styles = ("-", "--", "-.", ":")

    def curve(ax, knob, setting, objective, **kw):
        pts = _curve(rows, knob, setting, objective)
        if pts:
            x = [float(r["tflop"]) for r in pts]
            y = [float(r["score"]) for r in pts]
            ax.plot(x, y, color=colours.get(objective, "k"), marker="o", ms=3, **kw)

    flat = list(axes.flat)
    for ax, knob in zip(flat, knobs, strict=False):
        ref_knob, ref_setting = REFERENCE.get(knob, ("base", KNOBS["base"][0][0]))
        for objective in colours:
            curve(ax, ref_knob, ref_setting, objective, lw=1, ls=":", alpha=0.6)
        settings = list(dict.fromkeys(r["setting"] for r in rows if r["knob"] == knob))
        for i, setting in enumerate(settings):
            for objective in colours:
                curve(ax, knob, setting, objective, ls=styles[i % len(styles)], lw=1.6)
            ax.plot([], [], color="k", ls=styles[i % len(styles)], label=setting)
        ax.plot([], [], color="grey", ls=":", label="base" if ref_knob == "base" else ref_setting)
        ax.set_title(knob)
        ax.set_ylim(0, 1)
        ax.set_xlabel("training compute (TFLOP, matmuls counted)")
        ax.set_ylabel("score (mean max reward)")
        ax.legend(fontsize=7, loc="upper left", frameon=False)
        ax.grid(alpha=0.3)
    for ax in flat[len(knobs) :]:
        ax.axis("off")
    fig.suptitle(
        "Push-T recipe search, one knob at a time from a reference (dotted): score on 100 "
        "evaluation episodes; blue = regression, orange = flow, green = MIP"
    )
    report.save(fig, path)


def compare(rows: list[dict], other: list[dict], names: tuple[str, str]) -> str:
    """Two searches side by side, as markdown: every seed-0 run (and NFE read-out) both measured,
    at the last step both measured ("10000 of 20000" where a run is not finished in one of
    them), its score in each and the difference; then, for every knob and objective, the setting
    each search scores best among the knob's settings and its reference run (the base, or
    ``REFERENCE``) that both measured to their last step: the choice each search would make,
    with its margin (best score minus the runner-up's). Between the tables, the spread of the
    differences over the runs both finished: how far a run's score moves between the two
    searches, the scale a choice's margin is read against.
    ``names``: the column labels of ``rows`` and ``other``."""
    base = ("base", KNOBS["base"][0][0])
    last = {(r["knob"], r["setting"], r["objective"]): r["config"].steps for r in runs()}
    last |= {("nfe", f"{n} Euler steps", "flow"): last[(*base, "flow")] for n in NFES}

    def curves(rs: list[dict]) -> dict[tuple, dict[int, float]]:
        out: dict[tuple, dict[int, float]] = {}
        for r in rs:
            if str(r["seed"]) == "0":
                key = (r["knob"], r["setting"], r["objective"])
                out.setdefault(key, {})[int(r["step"])] = float(r["score"])
        return out

    mine, theirs = curves(rows), curves(other)
    at: dict[tuple, tuple[int, float, float]] = {}  # run -> (step, score in rows, in other)
    for key in (k for k in mine if k in theirs):
        common = set(mine[key]) & set(theirs[key])
        if common:
            step = max(common)
            at[key] = (step, mine[key][step], theirs[key][step])
    lines = [
        f"| knob | setting | objective | step | {names[0]} | {names[1]} | difference |",
        "|---|---|---|---|---|---|---|",
    ]
    for key, (step, a, b) in at.items():
        steps = str(step) if step == last.get(key) else f"{step} of {last.get(key, '?')}"
        lines.append(f"| {' | '.join(key)} | {steps} | {a:.3f} | {b:.3f} | {a - b:+.3f} |")
    finished = {key: v for key, v in at.items() if v[0] == last.get(key)}
    d = np.array([a - b for _, a, b in finished.values()])
    if len(d) > 1:
        lines += ["", f"{len(d)} runs finished in both: difference mean {d.mean():+.3f}, "
                  f"standard deviation {d.std(ddof=1):.3f}, median |difference| "
                  f"{np.median(abs(d)):.3f}, largest {d[np.argmax(abs(d))]:+.3f}"]  # fmt: skip
    lines += ["", f"| knob | objective | best in {names[0]} | margin | best in {names[1]} "
              "| margin | same |", "|---|---|---|---|---|---|---|"]  # fmt: skip
    for knob in (k for k in KNOBS if k not in ("base", "nfe")):
        reference = REFERENCE.get(knob, base)
        for objective in COLOURS:
            candidates = [(reference[1], (*reference, objective))] + [
                (setting, (knob, setting, objective)) for setting, *_ in KNOBS[knob]
            ]
            measured = [(label, finished[key]) for label, key in candidates if key in finished]
            if len(measured) < 2 or measured[0][0] != reference[1]:
                continue  # no choice to compare: the reference or every setting unfinished
            cells = []
            for i in (1, 2):
                ranked = sorted(measured, key=lambda m, i=i: -m[1][i])
                cells.append((ranked[0][0], ranked[0][1][i] - ranked[1][1][i]))
            (a, ma), (b, mb) = cells
            lines.append(f"| {knob} | {objective} | {a} | {ma:.3f} | {b} | {mb:.3f} | "
                         f"{'yes' if a == b else 'no'} |")  # fmt: skip
    return "\n".join(lines)
