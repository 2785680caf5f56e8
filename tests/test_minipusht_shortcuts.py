"""The few-step shortcut policies on Push-T (claim S1): a distilled objective trains through its
teacher, and the shortcuts study writes the table, the paired differences and the figure."""

from dataclasses import replace

import numpy as np
import pytest
import torch

from minipusht import data
from minipusht.policies import training, zoo
from minipusht.policies.chunk import FEATURE_DIMS, TrainConfig
from minipusht.studies import shortcuts

TINY = TrainConfig(objective="ctm", hidden=8, depth=1, steps=6, batch_size=32, ema=None)


@pytest.mark.parametrize("objective", ["ctm", "lmd"])
def test_a_distilled_policy_trains_its_teacher_first_and_counts_its_time(objective, tiny_demos):
    torch.set_num_threads(1)
    config = replace(TINY, objective=objective)
    policy, meta = training.train(config, tiny_demos, seed=0, progress=False)
    # The teacher is the flow of the same config, data and seed, now in the cache.
    teacher_config = replace(config, objective="flow")
    sha = data.load(tiny_demos).sha256
    assert training.find_checkpoint(teacher_config, sha, 0) is not None
    teacher_meta = training.train(teacher_config, tiny_demos, seed=0, progress=False)[1]
    assert meta["teacher_seconds"] == pytest.approx(teacher_meta["train_seconds"])
    assert meta["train_seconds"] > meta["teacher_seconds"]  # end to end: the student's own too
    # The map's network reads the observation plus the time gap (``OBS_EXTRA``).
    assert policy.net.obs_dim == config.n_obs * FEATURE_DIMS[config.obs] + 1
    history = np.tile([[100.0, 100.0, 256.0, 256.0, 0.5]], (3, config.n_obs, 1))
    for nfe in (1, 2):
        gen = torch.Generator().manual_seed(0)
        chunk = policy.predict(history, nfe=nfe, generator=gen)
        assert chunk.shape == (3, config.horizon, 2) and np.isfinite(chunk).all()


def test_meanflow_needs_no_teacher(tiny_demos):
    meta = training.train(replace(TINY, objective="meanflow"), tiny_demos, progress=False)[1]
    assert "teacher_seconds" not in meta
    assert training.find_checkpoint(replace(TINY, objective="flow"),
                                    data.load(tiny_demos).sha256, 0) is None  # fmt: skip


@pytest.mark.slow
def test_shortcuts_study_writes_its_table_pairs_and_figure(tiny_demos, tmp_path, monkeypatch):
    torch.set_num_threads(1)
    demos = str(tiny_demos)
    tiny = {o: zoo.Entry(replace(TINY, objective=o), demos, 0) for o in shortcuts.OBJECTIVES}
    monkeypatch.setattr(
        shortcuts, "needs", lambda seed: [replace(e, seed=seed) for e in tiny.values()]
    )
    out = tmp_path / "out"
    rows = shortcuts.STUDY(jobs=1, seeds=(0, 1), episodes=1, out_dir=out, progress=False)
    labels = ["mip", "ctm", "lmd", "meanflow", "flow NFE 2", "flow NFE 9"]
    assert [r["label"] for r in rows[:6]] == labels and len(rows) == 12
    ctm = [r for r in rows if r["label"] == "ctm"]
    assert all(r["teacher_minutes"] > 0 and r["train_minutes"] >= r["teacher_minutes"] for r in ctm)
    assert all(r["teacher_minutes"] == 0 for r in rows if r["label"] == "meanflow")
    import csv

    summary = list(csv.DictReader(open(out / "shortcuts.csv")))
    assert [s["label"] for s in summary] == labels
    assert {"score_mean", "success_mean", "train_minutes_mean", "paper_tool_hang_success"} <= set(
        summary[0]
    )
    assert summary[1]["paper_tool_hang_success"] == "0.46 / 0.37"  # CTM, Tool-Hang best / average
    paired = list(csv.DictReader(open(out / "shortcuts_paired.csv")))
    assert [p["label"] for p in paired if p["value"] == "score"] == labels[1:]
    assert all(p["baseline"] == "mip" and p["pairs"] == "2" for p in paired)
    assert (out / "shortcuts.png").stat().st_size > 0
