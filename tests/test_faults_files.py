"""Faults and bad input (issue 36): writes that cannot collide, one run per results folder,
one-line errors for truncated files, the same argument checks in every CLI, out-of-box actions.
"""

import multiprocessing
import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
import torch

from minipusht import data
from minipusht.policies import training
from minipusht.policies.chunk import TrainConfig
from toyexp.plumbing import files, records

ROOT = Path(__file__).resolve().parent.parent
REFERENCE = Path(__file__).parent / "data" / "pusht_reference.npz"


def _hammer(args: tuple[str, int, int]) -> int:
    """Write ``rows`` CSVs into one file ``n`` times; returns how many writes failed."""
    path, tag, n = args
    failed = 0
    for i in range(n):
        try:
            records.write_csv(Path(path), [{"writer": tag, "i": i, "x": "y" * 200}] * 20)
        except OSError:
            failed += 1
    return failed


def test_two_processes_writing_one_csv_never_collide(tmp_path):
    path = tmp_path / "table.csv"
    context = multiprocessing.get_context("spawn")
    with context.Pool(2) as pool:
        failures = pool.map(_hammer, [(str(path), 0, 100), (str(path), 1, 100)])
    assert failures == [0, 0]
    rows = records.read_csv(path)  # whole: one writer's 20 rows, never a mix or a torn file
    assert len(rows) == 20 and len({r["writer"] for r in rows}) == 1
    assert [p.name for p in tmp_path.iterdir()] == ["table.csv"]  # no temporary file left


def test_an_exception_inside_an_atomic_write_keeps_the_old_file(tmp_path):
    path = files.write_text(tmp_path / "run.txt", "old\n")
    with pytest.raises(KeyboardInterrupt):
        with files.atomic(path) as f:
            f.write("half")
            raise KeyboardInterrupt
    assert path.read_text() == "old\n" and [p.name for p in tmp_path.iterdir()] == ["run.txt"]


HOLD = """
import sys, time
from toyexp.plumbing import files
with files.hold(sys.argv[1]):
    print("held", flush=True)
    time.sleep(float(sys.argv[2]))
"""


def test_a_second_run_into_a_held_folder_is_refused_and_a_stale_lock_taken_over(tmp_path):
    env = os.environ | {"PYTHONPATH": str(ROOT)}
    holder = subprocess.Popen([sys.executable, "-c", HOLD, str(tmp_path), "30"], env=env,
                              stdout=subprocess.PIPE, text=True)  # fmt: skip
    try:
        assert holder.stdout.readline().strip() == "held"
        assert (tmp_path / files.LOCK_NAME).read_text().strip() == str(holder.pid)
        with pytest.raises(files.FolderBusy, match=rf"in use by another run \(pid {holder.pid}"):
            with files.hold(tmp_path):
                pass
        # The CLIs say it in one line and exit 2, before any work.
        done = subprocess.run([sys.executable, "-m", "toyexp", "--out", str(tmp_path)], env=env,
                              capture_output=True, text=True, timeout=60)  # fmt: skip
        assert done.returncode == 2
        assert done.stderr.strip().splitlines() == [
            f"error: {tmp_path} is in use by another run (pid {holder.pid}, lock "
            f"{tmp_path / files.LOCK_NAME}); wait for it to finish or pass another --out"
        ]
    finally:
        holder.kill()
        holder.wait()
    # The holder died without removing its lock (SIGKILL): the file is left, the lock is not.
    assert (tmp_path / files.LOCK_NAME).read_text().strip() == str(holder.pid)
    with files.hold(tmp_path) as lock:
        assert lock.read_text().strip() == str(os.getpid())
    assert not lock.exists()  # released and removed at the end


def _truncations(path: Path) -> list[bytes]:
    whole = path.read_bytes()
    return [b"", whole[:1], whole[:100], whole[: len(whole) // 2], whole[:-1]]


def _one_line(error: BaseException, path: Path, fix: str) -> None:
    text = str(error)
    assert "\n" not in text and text.startswith(f"{path}: ") and fix in text, text


@pytest.fixture(scope="module")
def tiny_policy(tmp_path_factory):
    """A 10-step MIP trained into a temporary cache, and its demonstrations."""
    folder = tmp_path_factory.mktemp("faults")
    ds = data.collect("deterministic", 1, seed=5, progress=False)
    demos = folder / "demos.npz"
    data.save(ds, demos)
    config = TrainConfig(objective="mip", hidden=16, depth=1, steps=10, batch_size=32)
    saved = training.CACHE_DIR, training.SHIPPED_DIR
    training.CACHE_DIR, training.SHIPPED_DIR = folder / "cache", folder / "shipped"
    torch.set_num_threads(1)
    try:
        _, meta = training.train(config, demos, seed=0, progress=False)
    finally:
        training.CACHE_DIR, training.SHIPPED_DIR = saved
    return folder, demos, config, Path(meta["path"])


def test_truncated_checkpoints_fail_in_one_line_or_retrain_when_cached(tiny_policy, monkeypatch):
    folder, demos, config, path = tiny_policy
    monkeypatch.setattr(training, "CACHE_DIR", folder / "cache")
    monkeypatch.setattr(training, "SHIPPED_DIR", folder / "shipped")
    whole = path.read_bytes()
    for cut in _truncations(path):
        path.write_bytes(cut)
        with pytest.raises(ValueError) as error:
            training.load_checkpoint(path)
        _one_line(error.value, path, "delete it and rerun")
        with pytest.warns(UserWarning, match="unreadable checkpoint"):  # cached: retrained
            training.train(config, demos, seed=0, progress=False)
        assert training.load_checkpoint(path)  # the retrained file replaced the broken one
    # A corrupt shipped checkpoint is an error, never silently replaced.
    shipped = folder / "shipped" / path.name
    shipped.parent.mkdir(exist_ok=True)
    shipped.write_bytes(whole[: len(whole) // 2])
    with pytest.raises(ValueError) as error:
        training.train(config, demos, seed=0, progress=False)
    _one_line(error.value, shipped, f"git checkout -- {shipped}")
    shipped.unlink()


def test_eval_of_a_truncated_checkpoint_is_one_line_and_exit_2(tiny_policy):
    folder, _, _, path = tiny_policy
    bad = folder / "bad.pt"
    bad.write_bytes(path.read_bytes()[:200])
    done = subprocess.run(
        [sys.executable, "-m", "minipusht", "eval", "--checkpoint", str(bad), "--episodes", "1"],
        env=os.environ | {"PYTHONPATH": str(ROOT)}, capture_output=True, text=True, timeout=120,
    )  # fmt: skip
    assert done.returncode == 2
    lines = done.stderr.strip().splitlines()
    assert len(lines) == 1, done.stderr
    assert lines[0].startswith(f"python -m minipusht eval: error: {bad}: unreadable checkpoint")


def test_truncated_datasets_and_reference_files_fail_in_one_line(tiny_policy, tmp_path):
    _, demos, _, _ = tiny_policy
    for cut in _truncations(demos):
        bad = tmp_path / "deterministic_s5_n1.npz"
        bad.write_bytes(cut)
        with pytest.raises(ValueError) as error:
            data.load(bad)
        _one_line(error.value, bad, "python -m minipusht collect --style deterministic --seed 5")
    keys = ("reset_states", "actions", "states")
    fix = "re-record it with tests/data/make_pusht_reference.py"
    assert files.read_npz(REFERENCE, keys, fix)["actions"].shape[-1] == 2
    for cut in _truncations(REFERENCE):
        bad = tmp_path / "pusht_reference.npz"
        bad.write_bytes(cut)
        with pytest.raises(files.UnreadableFile) as error:
            files.read_npz(bad, keys, fix)
        _one_line(error.value, bad, fix)


@pytest.mark.parametrize(
    "argv",
    [
        ["toyexp", "--jobs", "0"],
        ["minipusht", "p1", "--jobs", "-3"],
        ["minipusht", "zoo", "--jobs", "0"],
        ["minipusht", "train", "--seed", "-1"],
        ["minipusht", "p1", "--seeds", "-1"],
        ["theory", "--seed", "-1"],
        ["toyexp.population", "--seed", "-1"],
        ["toyexp", "--seeds", "x"],
    ],
)
def test_jobs_and_seeds_are_checked_alike_in_every_cli(argv):
    done = subprocess.run([sys.executable, "-m", *argv], env=os.environ | {"PYTHONPATH": str(ROOT)},
                          capture_output=True, text=True, timeout=60)  # fmt: skip
    assert done.returncode == 2
    low = 1 if argv[-2] == "--jobs" else 0
    last = done.stderr.strip().splitlines()[-1]
    assert last.endswith(f"error: argument {argv[-2]}: expected an integer >= {low}, "
                         f"got {argv[-1]!r}"), last  # fmt: skip


def test_evaluate_refuses_fewer_than_one_episode(tiny_policy):
    from minipusht.policies import evaluation

    _, _, _, path = tiny_policy
    policy, _ = training.load_checkpoint(path)
    for episodes in (0, -1):
        with pytest.raises(ValueError, match=f"episodes must be an integer >= 1, got {episodes}"):
            evaluation.evaluate(policy, episodes, progress=False)


def test_an_action_outside_the_box_is_clipped_to_it():
    import gymnasium as gym

    import minipusht  # noqa: F401  (registers the env)

    far, edge = (gym.make("minipusht/PushT-v0", render_mode=None) for _ in range(2))
    far.reset(seed=3)
    edge.reset(seed=3)
    for _ in range(30):
        obs_far, *_ = far.step([1e6, -1e6])
        obs_edge, *_ = edge.step([512.0, 0.0])
        np.testing.assert_array_equal(obs_far, obs_edge)  # the same as the clipped action
    assert far.unwrapped.last_action == (512.0, 0.0)
    assert 0 <= obs_far[0] <= 512 and 0 <= obs_far[1] <= 512
