"""The training-recipe search: closed-loop score against training time, one knob at a time.

    python -m minipusht recipe --jobs 2                      # every knob, into outputs/
    python -m minipusht recipe --knobs size ema --objectives flow
    python -m minipusht recipe --out minipusht/results       # extend the committed results
    python -m minipusht recipe --out A --compare B           # print search A beside search B
    python -m minipusht recipe --out A --time-with B         # A/recipe_time.png from A and B

Every run starts from ``BASE`` (the ``TrainConfig`` default before this search) and changes one
knob. While it trains it is paused at ``CURVE_POINTS`` evenly spaced steps and its current
weights (the averaged ones under EMA) are scored in closed loop on 100 validation states
(``data.validation_reset_seeds(0, 100)``, those of every committed run: the recipe is chosen
on them, so reported numbers use the test states instead), so every run is a learning curve of
score (the paper's metric: mean over episodes of the maximum reward
``clip(coverage / 0.95, 0, 1)``) and success (coverage > 0.95) against training seconds.
Flow's finished runs are also read out at other numbers of Euler steps (knob ``nfe``, no
training).

Runs already in ``<out>/recipe_runs.csv`` are skipped, so the search resumes across sessions;
``recipe.csv`` (the last point of every run), ``recipe.png`` and ``recipe_time.png`` are
rewritten from it (``recipe_figures``).
Training seconds are measured per process while ``--jobs`` processes share the machine.
"""

from __future__ import annotations

import time
from dataclasses import replace
from pathlib import Path

from minipusht import report
from minipusht.policies.chunk import TrainConfig
from minipusht.policies.training import flop_per_step
from minipusht.studies import Option, Study, common
from toyexp.plumbing import records, sweep

# The TrainConfig default before this search (the default now is the search's outcome).
BASE = TrainConfig(arch="mlp", obs="keypoints", hidden=128, depth=3, steps=20_000, ema=None,
                   action_frame="absolute", ema_warmup=False, precision="fp32")  # fmt: skip
BASE_DATA = "deterministic_s0_n1000"
OBJECTIVES = ("regression", "flow", "mip")
CURVE_POINTS = 4
CURVE_POINTS_OF = {"long": 10, "budget": 6}  # knobs measured more often than CURVE_POINTS
EPISODES = 100
NFES = (1, 3, 20)  # flow's read-outs beside its default 9
# The best combination of single-knob settings found (knob "combined"), and mixed precision.
COMBINED = {"hidden": 256, "depth": 4, "obs": "block", "action_frame": "block", "ema": 0.999,
            "ema_warmup": True}  # fmt: skip
BF16 = {"precision": "bf16"}
# knob -> [(setting label, TrainConfig changes, dataset or None for BASE_DATA, objectives)]
KNOBS: dict[str, list[tuple[str, dict, str | None, tuple[str, ...]]]] = {
    "base": [("128x3, 20k, batch 256, lr 1e-3", {}, None, OBJECTIVES)],
    "size": [
        ("64x3", {"hidden": 64}, None, OBJECTIVES),
        ("256x4", {"hidden": 256, "depth": 4}, None, OBJECTIVES),
        ("128x6", {"depth": 6}, None, OBJECTIVES),
    ],
    "steps": [("60k", {"steps": 60_000}, None, OBJECTIVES)],
    "batch": [
        ("64", {"batch_size": 64}, None, OBJECTIVES),
        ("1024", {"batch_size": 1024, "steps": 10_000}, None, OBJECTIVES),
    ],
    "lr": [
        ("3e-4", {"lr": 3e-4}, None, OBJECTIVES),
        ("3e-3", {"lr": 3e-3}, None, OBJECTIVES),
        ("warm-up 5% + cosine to 0", {"warmup": 0.05, "lr_schedule": "cosine"}, None, OBJECTIVES),
        (
            "warm-up 5% + linear to 0.1",
            {"warmup": 0.05, "lr_schedule": "linear", "lr_final": 0.1},
            None,
            OBJECTIVES,
        ),
    ],
    "ema": [
        ("0.999 with warm-up", {"ema": 0.999, "ema_warmup": True}, None, OBJECTIVES),
        ("0.995 with warm-up", {"ema": 0.995, "ema_warmup": True}, None, OBJECTIVES),
    ],
    "obs": [
        ("state", {"obs": "state"}, None, OBJECTIVES),
        ("block frame", {"obs": "block"}, None, OBJECTIVES),
    ],
    "action_frame": [
        ("relative", {"action_frame": "relative"}, None, OBJECTIVES),
        ("block", {"action_frame": "block"}, None, OBJECTIVES),
    ],
    "demos": [
        ("200", {}, "deterministic_s0_n200", OBJECTIVES),
        ("500", {}, "deterministic_s0_n500", OBJECTIVES),
    ],
    "expert": [("previous expert: push 8 px, travel 25 px", {}, "slow_expert", OBJECTIVES)],
    "time_sampling": [
        ("logit-normal", {"time_sampling": "logit_normal"}, None, ("flow",)),
        ("beta(1.5, 1)", {"time_sampling": "beta"}, None, ("flow",)),
    ],
    "arch": [("U-Net 16 ch., 2 levels", {"arch": "unet", "hidden": 16, "depth": 2}, None,
              OBJECTIVES)],
    # How far training keeps paying: the combination below, five times longer.
    "long": [
        ("256x4, block-frame obs, EMA 0.999, 100k steps",
         {"hidden": 256, "depth": 4, "obs": "block", "ema": 0.999, "ema_warmup": True,
          "steps": 100_000}, None, OBJECTIVES),
    ],
    # Not one knob: the best settings of the single-knob runs so far, combined (a candidate).
    "combined": [
        ("256x4, block-frame obs, EMA 0.999",
         {"hidden": 256, "depth": 4, "obs": "block", "ema": 0.999, "ema_warmup": True}, None,
         OBJECTIVES),
        ("256x4, block-frame obs and actions, EMA 0.999", COMBINED, None, OBJECTIVES),
    ],
    # The last combination trained in bfloat16 mixed precision (minipusht.bench): same
    # steps, then what the saved time buys.
    "precision": [("combined, bf16 autocast", COMBINED | BF16, None, OBJECTIVES)],
    "budget": [("combined, bf16, 60k steps", COMBINED | BF16 | {"steps": 60_000}, None,
                OBJECTIVES)],
    # One knob at a time again, now from the bf16 combination.
    "on_combined": [
        ("lr 3e-3", COMBINED | BF16 | {"lr": 3e-3}, None, OBJECTIVES),
        ("384x4", COMBINED | BF16 | {"hidden": 384}, None, ("regression", "flow")),
        ("flow t ~ logit-normal", COMBINED | BF16 | {"time_sampling": "logit_normal"}, None,
         ("flow",)),
        ("flow t ~ beta(1.5, 1)", COMBINED | BF16 | {"time_sampling": "beta"}, None, ("flow",)),
    ],
    # The temporal U-Net in place of the MLP, on the combination's frames and EMA; float32, as
    # bf16 autocast does not speed its small convolutions up (python -m minipusht.bench).
    "unet": [("U-Net 16 ch., 2 levels", COMBINED | {"arch": "unet", "hidden": 16, "depth": 2},
              None, OBJECTIVES)],
}  # fmt: skip
# The dotted reference curves of a knob's panel: the base, or for the knobs varied from the
# bf16 combination that combination (knob "precision").
REFERENCE = {k: ("precision", "combined, bf16 autocast") for k in ("budget", "on_combined", "unet")}
# The contenders of the time figure (recipe_time.png): (knob, setting).
CONTENDERS = (("budget", "combined, bf16, 60k steps"), ("unet", "U-Net 16 ch., 2 levels"))
BUDGET_SECONDS = 600  # the recipe's target: one policy in <= 10 minutes on one core


# Datasets the search makes itself (not shipped): name -> (style, episodes, ExpertConfig changes).
MADE_DATA = {"slow_expert": ("deterministic", 1000, {"max_push": 8.0, "travel_step": 25.0})}


def dataset_path(name: str) -> str:
    """A shipped dataset's name as is; a ``MADE_DATA`` one collected once into outputs/."""
    if name not in MADE_DATA:
        return name
    from minipusht import data
    from minipusht.expert import ExpertConfig

    style, episodes, changes = MADE_DATA[name]
    path = report.OUTPUTS_DIR / "data" / f"{name}_{style}_s0_n{episodes}.npz"
    if not path.exists():
        ds = data.collect(style, episodes, 0, config=ExpertConfig(**changes), progress=False)
        data.save(ds, path)
    return str(path)


def runs(knobs=None, objectives=OBJECTIVES, seeds=(0,), settings=None) -> list[dict]:
    """The runs of ``knobs`` (default: all; only the ``settings`` named, if given), as dicts
    with knob, setting, objective, seed, config and dataset."""
    unknown = set(knobs or ()) - set(KNOBS)
    if unknown:
        raise ValueError(f"unknown knob {sorted(unknown)[0]!r}; valid: {', '.join(KNOBS)}")
    known = [setting for knob in knobs or KNOBS for setting, *_ in KNOBS[knob]]
    missing = [s for s in settings or () if s not in known]
    if missing:
        raise ValueError(f"unknown setting {missing[0]!r}; valid: {'; '.join(known)}")
    out = []
    for knob in knobs or KNOBS:
        for setting, changes, dataset, allowed in KNOBS[knob]:
            if settings is not None and setting not in settings:
                continue
            for objective in (o for o in objectives if o in allowed):
                for seed in seeds:
                    config = replace(BASE, objective=objective, **changes)
                    out.append(
                        {"knob": knob, "setting": setting, "objective": objective, "seed": seed,
                         "config": config, "dataset": dataset or BASE_DATA}
                    )  # fmt: skip
    return out


def _score(policy, nfe=None) -> dict:
    from minipusht import data

    states = data.validation_reset_seeds(0, EPISODES)  # a choice: never the test states
    r = common.rollout(policy, EPISODES, nfe=nfe, reset_seeds=states)
    return {
        "score": round(r["score"], 4),
        "success": round(r["success"], 4),
        "episode_steps": round(float(r["steps"].mean()), 1),
    }


def _key(row: dict) -> tuple:
    return (row["knob"], row["setting"], row["objective"], str(row["seed"]))


def _complete(rows: list[dict], run: dict) -> bool:
    """Whether ``rows`` hold the last learning-curve point of ``run``."""
    last = str(run["config"].steps)
    return any(_key(r) == _key(run) and str(r["step"]) == last for r in rows)


def _run_one(run: dict) -> tuple[dict | None, list[dict]]:
    """Train one run, writing each learning-curve point to ``run["csv"]`` as it is measured
    (an interrupted run leaves its curve so far); flow's base run is also read out at ``NFES``.
    Returns (the last point, the read-out rows still to write), or (None, []) when another
    process has completed the run in the meantime."""
    import torch

    from minipusht.policies.training import train

    path = run["csv"]
    if path.exists() and _complete(report.read_csv(path), run):
        return None, []
    _drop(path, _key(run))  # the partial curve of an interrupted attempt
    torch.set_num_threads(1)
    flop = flop_per_step(run["config"])
    head = {k: run[k] for k in ("knob", "setting", "objective", "seed")}

    def curve(policy, point: dict) -> dict:
        measured = _score(policy)
        head["parameters"] = policy.n_parameters()
        tflop = round(point["step"] * flop / 1e12, 3)
        _append(path, [head | {"nfe": ""} | point | measured | {"tflop": tflop}])
        return measured

    policy, meta = train(
        run["config"], dataset_path(run["dataset"]), run["seed"], progress=run["progress"],
        retrain=True,
        curve=curve, curve_points=run["points"],
    )  # fmt: skip
    last = meta["curve"][-1]
    rows = []
    if run["objective"] == "flow" and run["knob"] == "base":
        point = {"step": last["step"], "train_seconds": last["train_seconds"]}
        point["tflop"] = round(last["step"] * flop / 1e12, 3)
        for nfe in NFES:
            rows.append(head | {"knob": "nfe", "setting": f"{nfe} Euler steps", "nfe": nfe}
                        | point | _score(policy, nfe))  # fmt: skip
    return head | last, rows


def run(
    *, knobs, objectives, seeds, jobs, out_dir, settings, table, compare, time_with, progress
) -> list[dict]:
    """Train and score every run of ``knobs`` whose curve ``out_dir/recipe_runs.csv`` does not
    hold to its last step yet; with ``table`` only print those results as a markdown table, with
    ``compare`` (another search's folder) only print the two side by side, with ``time_with``
    (another search's folder) only draw ``out_dir/recipe_time.png`` from the two searches' runs.
    ``progress``: a training progress bar per run when one job trains at a time."""
    out_dir = common.out_dir("recipe", out_dir)
    path = out_dir / "recipe_runs.csv"
    if table or compare:
        return _print(path, compare)
    if time_with:
        return _draw_time(out_dir, Path(time_with))
    rows = report.read_csv(path) if path.exists() else []
    todo = [
        r
        | {
            "csv": path,
            "points": CURVE_POINTS_OF.get(r["knob"], CURVE_POINTS),
            "progress": progress and jobs == 1,
        }
        for r in runs(knobs, objectives, seeds, settings)
        if not _complete(rows, r)
    ]
    print(f"recipe: {len(todo)} runs to train (results in {path})", flush=True)
    start = time.perf_counter()
    for last, extra in sweep.run(_run_one, todo, jobs, ordered=False):
        if last is None:
            continue
        rows = _append(path, extra) if extra else report.read_csv(path)
        print(
            f"  {last['knob']:13s} {last['setting']:30s} {last['objective']:10s} "
            f"score {last['score']:.3f} success {last['success']:.2f} "
            f"({last['train_seconds']:.0f} s, {time.perf_counter() - start:.0f} s so far)",
            flush=True,
        )
    rows = report.read_csv(path) if path.exists() else []
    if rows:
        from minipusht.studies.recipe_figures import write_summary

        write_summary(rows, out_dir)
    return rows


def _print(path: Path, compare: str | None) -> list[dict]:
    """``--table``: print the search at ``path`` as a markdown table; ``--compare``: print it
    beside the search in the folder ``compare``. Trains nothing."""
    from minipusht.studies import recipe_figures

    paths = [path] + ([Path(compare) / "recipe_runs.csv"] if compare else [])
    for needed in paths:
        if not needed.exists():
            raise FileNotFoundError(f"no recipe results at {needed}")
    rows = [report.read_csv(p) for p in paths]
    if compare:
        names = (path.parent.name, Path(compare).resolve().name)
        print(recipe_figures.compare(rows[0], rows[1], names))
    else:
        print(recipe_figures.table(rows[0]))
    return []


def _draw_time(out_dir: Path, other: Path) -> list[dict]:
    """``--time-with``: ``out_dir/recipe_time.png`` from the contenders' runs of two searches,
    each curve labelled with its folder (e.g. the U-Net's float32 runs under the AVX2 caps, the
    bf16 MLP's on a native-bf16 path: the two cannot share one kernel path). Trains nothing."""
    from minipusht.studies import recipe_figures

    paths = [out_dir / "recipe_runs.csv", other / "recipe_runs.csv"]
    for needed in paths:
        if not needed.exists():
            raise FileNotFoundError(f"no recipe results at {needed}")
    rows, found_in = [], {}
    for i, p in enumerate(paths):  # OUT first: a contender in both is drawn from OUT
        for r in report.read_csv(p):
            key = (r["knob"], r["setting"])
            if key in CONTENDERS and found_in.setdefault(key, i) == i:
                rows.append(r)
    missing = [c for c in CONTENDERS if c not in found_in]
    if missing:
        raise ValueError(f"no runs of {missing} in {paths[0].parent} or {paths[1].parent}")
    source = {key: paths[i].parent.resolve().name for key, i in found_in.items()}
    recipe_figures.plot_time(rows, out_dir / "recipe_time.png", source)
    print(f"wrote {out_dir / 'recipe_time.png'}")
    return rows


def _drop(path: Path, key: tuple) -> None:
    """Remove the rows of ``key`` from the CSV at ``path`` (under its lock)."""
    records.rewrite_csv(path, lambda rows: [r for r in rows if _key(r) != key])


def _append(path: Path, new: list[dict]) -> list[dict]:
    """Add ``new`` rows to the CSV at ``path`` under its lock (several ``recipe`` processes may
    share one results folder) and return all its rows."""
    return records.rewrite_csv(path, lambda rows: rows + new)


STUDY = Study(
    name="recipe",
    summary="the training-recipe search: score against training time, one knob at a time",
    description=(
        "Train every (knob, setting, objective) of the recipe search that is not yet in "
        "OUT/recipe_runs.csv, with a learning curve of closed-loop score; write recipe_runs.csv, "
        "recipe.csv and recipe.png to --out (default outputs/minipusht/recipe; the committed "
        "search is minipusht/results)."
    ),
    run=run,
    episodes=None,  # every curve point is scored on EPISODES episodes
    options=(
        Option("knobs", None, choices=list(KNOBS), nargs="+"),
        Option("settings", None, "only these settings' labels", nargs="+"),
        Option("objectives", OBJECTIVES, choices=OBJECTIVES, nargs="+"),
        Option(
            "table", help="only print OUT's results as a markdown table", flag=True, only_reads=True
        ),
        Option(
            "compare",
            None,
            "only print OUT's search beside the one in this folder: every run's score in both at "
            "the last step both measured, and the setting each would choose per knob",
            only_reads=True,
        ),
        Option(
            "time_with",
            None,
            "only draw OUT/recipe_time.png, the two contenders against training minutes, from "
            "OUT's runs and this folder's (a contender in both is taken from OUT)",
            only_reads=True,
        ),
    ),
)
