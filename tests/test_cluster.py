"""Sweeps on a real dask ``LocalCluster`` (``toyexp.plumbing.cluster``): two worker processes, each
with its own working directory and its own empty checkpoint cache (``MINIPUSHT_CACHE_DIR``), so a
checkpoint written on the wrong disk never reaches the caller and fails the test.

Checked: the zoo's checkpoints come back into the caller's cache equal to a serial run's; a
second ``prepare`` trains nothing; a toy sweep gives the serial results bit for bit; the toy
command with ``--scheduler`` reproduces its committed tiny-settings CSVs; a killed worker
loses only its task, and a task that raises is named while the others are kept.
"""

import csv
import os
import shutil
import signal
import sys
import threading
import time
from pathlib import Path

import pytest
import torch

# One worker runs the module: its tests share one LocalCluster (the module-scoped dask_client).
pytestmark = pytest.mark.xdist_group("test_cluster")

distributed = pytest.importorskip(
    "distributed", reason="dask.distributed is not installed (pip install -e .[cluster])"
)
import cloudpickle  # noqa: E402  (comes with dask)
import dask  # noqa: E402

from minipusht.policies import training, zoo  # noqa: E402
from minipusht.policies.chunk import TrainConfig  # noqa: E402
from toyexp.plumbing import cluster, sweep  # noqa: E402

# The functions below run inside the workers (client.run): ship them by value, not by a module
# name the workers cannot import.
cloudpickle.register_pickle_by_value(sys.modules[__name__])

FIXTURE = Path(__file__).parent / "data" / "cluster"
TINY = {"hidden": 8, "depth": 1, "steps": 5, "batch_size": 32, "arch": "mlp"}


def _chdir_home(dask_worker) -> str:
    os.chdir(dask_worker.local_directory)
    return os.getcwd()


@pytest.fixture(scope="module")
def dask_client(tmp_path_factory):
    """A LocalCluster of two single-thread worker processes with their own folders; a killed
    task fails at once (allowed-failures 0) and each worker holds one task at a time."""
    root = tmp_path_factory.mktemp("workers")
    settings = {
        "distributed.scheduler.allowed-failures": 0,
        "distributed.scheduler.worker-saturation": 1.0,
    }
    with dask.config.set(settings):
        local = distributed.LocalCluster(
            n_workers=0, threads_per_worker=1, processes=True, dashboard_address=None
        )
        homes = []
        for i in range(2):
            home = root / f"worker{i}"
            (home / "cache").mkdir(parents=True)
            homes.append(home)
            options = dict(local.new_spec["options"], local_directory=str(home))
            options["env"] = {training.CACHE_VARIABLE: str(home / "cache")}
            local.worker_spec[f"w{i}"] = {"cls": distributed.Nanny, "options": options}
        local.sync(local._correct_state)
        client = distributed.Client(local)
        client.wait_for_workers(2, timeout=120)
        client.run(_chdir_home)
        try:
            yield client, homes
        finally:
            sweep.use(None)
            client.close()
            local.close()


@pytest.fixture(scope="module")
def tiny(tmp_path_factory, expert_demos):
    """Two tiny zoo entries on a two-episode dataset, and their checkpoints trained serially."""
    folder = tmp_path_factory.mktemp("tiny")
    path = Path(shutil.copyfile(expert_demos("deterministic"), folder / "demos.npz"))
    entries = [
        zoo.Entry(TrainConfig(objective="regression", **TINY), str(path), 0),
        zoo.Entry(TrainConfig(objective="mip", **TINY), str(path), 1),
    ]
    with pytest.MonkeyPatch.context() as mp:
        mp.setattr(training, "CACHE_DIR", folder / "serial")
        zoo.prepare(entries, jobs=1, progress=False)
    return entries, folder / "serial"


def _contents(folder: Path) -> dict[str, dict]:
    """Every checkpoint of ``folder`` without its training time (the one non-reproducible
    field): weights, normalisers, loss history, key."""
    out = {}
    for p in sorted(folder.iterdir()):
        state = torch.load(p, map_location="cpu", weights_only=True)
        state.pop("train_seconds")
        out[p.name] = state
    return out


def _equal(a, b) -> bool:
    if isinstance(a, torch.Tensor):
        return torch.equal(a, b) and a.dtype == b.dtype
    if isinstance(a, dict):
        return a.keys() == b.keys() and all(_equal(a[k], b[k]) for k in a)
    if isinstance(a, list | tuple):
        return len(a) == len(b) and all(_equal(x, y) for x, y in zip(a, b, strict=True))
    if isinstance(a, float) and isinstance(b, float) and a != a:
        return b != b  # nan where the other has nan
    return a == b


@pytest.fixture
def on_cluster(dask_client, tmp_path, monkeypatch):
    """The caller: its own empty cache, every sweep on the cluster."""
    client, homes = dask_client
    monkeypatch.setattr(training, "CACHE_DIR", tmp_path / "caller")
    sweep.use(client.get_executor())
    yield client, homes, tmp_path / "caller"
    sweep.use(None)


def test_zoo_checkpoints_come_back_to_the_callers_cache(on_cluster, tiny, capsys):
    client, homes, cache = on_cluster
    entries, serial = tiny
    zoo.prepare(entries, progress=True)
    err = capsys.readouterr().err
    assert "zoo: 100%" in err and "2/2" in err  # one bar for the sweep, advanced per task
    assert sorted(p.name for p in cache.iterdir()) == sorted(p.name for p in serial.iterdir())
    assert _equal(_contents(cache), _contents(serial))  # what a serial run makes, bit for bit
    for home in homes:  # the workers trained in folders of their own, left nothing cached
        assert list((home / "cache").iterdir()) == []
    before = {p.name: p.stat().st_mtime_ns for p in cache.iterdir()}
    zoo.prepare(entries, progress=True)
    assert "training" not in capsys.readouterr().out  # nothing asked of the workers
    assert {p.name: p.stat().st_mtime_ns for p in cache.iterdir()} == before
    # Evaluation tasks get the caller's checkpoints: no worker loads (or trains) its own.
    from minipusht.studies import common

    rows = common.evaluate_entries(entries, 2, 1, False, common.method_key)
    for home in homes:
        assert list((home / "cache").iterdir()) == []
    sweep.use(None)
    assert rows == common.evaluate_entries(entries, 1, 1, False, common.method_key)


def test_a_toy_sweep_on_the_cluster_equals_the_serial_one(on_cluster):
    """Metrics and every prediction of four tiny toy networks, bit for bit (timings aside)."""
    import numpy as np

    from toyexp.__main__ import execute
    from toyexp.runner import make_jobs, parse_spec

    specs = [parse_spec("regression"), parse_spec("mip")]
    jobs = make_jobs(["sin_inverse"], specs, seeds=[0, 1], steps=[5], conds=None,
                     losses=["l2"], full=False)  # fmt: skip
    remote = execute(jobs, 2, progress=False, sequential=True)
    sweep.use(None)
    torch.set_num_threads(1)  # as every worker runs
    local = execute(jobs, 1, progress=False, sequential=True)

    def by_job(results):
        return {repr(r["job"]): r for r in sorted(results, key=lambda r: repr(r["job"]))}

    remote, local = by_job(remote), by_job(local)
    assert len(remote) == len(jobs) and remote.keys() == local.keys()
    for job, mine in remote.items():
        drop = ("train_s", "eval_s")
        rows = [{k: v for k, v in row.items() if k not in drop} for row in mine["rows"]]
        assert _equal(rows, [{k: v for k, v in row.items() if k not in drop}
                             for row in local[job]["rows"]])  # fmt: skip
        for label, preds in mine["preds"].items():
            for name, value in preds.items():
                other = local[job]["preds"][label][name]
                assert (value is None and other is None) or np.array_equal(value, other)


def _read(path: Path) -> list[dict]:
    with open(path, newline="") as f:
        return [
            {k: v for k, v in row.items() if not k.startswith(("train_s", "eval_s"))}
            for row in csv.DictReader(f)
        ]


def test_the_toy_command_with_scheduler_reproduces_its_committed_csvs(dask_client, tmp_path):
    """The committed tables were written serially (``--jobs 1``), same command otherwise; the
    timing columns are left out of them and of the comparison."""
    from toyexp.__main__ import main

    client, _ = dask_client
    argv = ["--task", "sin_inverse", "--objectives", "regression", "--seeds", "0", "1"]
    argv += ["--steps", "5", "--sequential", "--quiet", "--out", str(tmp_path)]
    try:
        with distributed.get_task_stream(client) as stream:
            main([*argv, "--scheduler", client.scheduler.address])
    finally:
        sweep.use(None)
    assert len(stream.data) == 2  # both networks trained on the workers
    for name in ("runs", "summary", "pairs"):
        csv_name = f"sin_inverse-paper_{name}.csv"
        assert _read(tmp_path / csv_name) == _read(FIXTURE / csv_name), csv_name


def _hang_on_seed(seed: int, marker: str, dask_worker=None) -> None:
    """In a worker: training ``seed`` writes this process's id to ``marker`` and sleeps."""
    real = getattr(training.fit, "real", training.fit)

    def fit(*args, **kwargs):
        if kwargs.get("seed") == seed:
            Path(marker).write_text(str(os.getpid()))
            time.sleep(300)
        return real(*args, **kwargs)

    fit.real = real
    training.fit = fit


def _unhang(dask_worker=None) -> None:
    training.fit = getattr(training.fit, "real", training.fit)


def test_a_killed_worker_loses_only_its_task(on_cluster, tiny, tmp_path, capsys):
    client, _, cache = on_cluster
    entries, serial = tiny
    marker = tmp_path / "hung.pid"
    client.run(_hang_on_seed, 1, str(marker))

    def kill_when_hung() -> None:
        for _ in range(600):
            if marker.exists() and marker.read_text():
                os.kill(int(marker.read_text()), signal.SIGKILL)
                return
            time.sleep(0.1)

    killer = threading.Thread(target=kill_when_hung, daemon=True)
    killer.start()
    try:
        with pytest.raises(RuntimeError, match="1 of 2 policies failed") as failed:
            zoo.prepare(entries, progress=False)
    finally:
        killer.join(timeout=5)
        client.run(_unhang)
    assert entries[1].label in str(failed.value) and "KilledWorker" in str(failed.value)
    survivor = zoo.find_checkpoint(entries[0].config, zoo.dataset_sha256(entries[0].dataset), 0)
    assert sorted(p.name for p in cache.iterdir()) == [survivor.name]  # no partial file
    client.wait_for_workers(2, timeout=120)  # the nanny restarts the killed one
    capsys.readouterr()
    zoo.prepare(entries, progress=False)
    assert "training 1 policies" in capsys.readouterr().out  # only the lost one
    assert _equal(_contents(cache), _contents(serial))


def test_a_task_that_raises_is_named_and_the_others_are_kept(on_cluster, tiny, monkeypatch):
    """A dataset the caller reads by a relative path that the workers (in their own working
    directories) do not have: that task fails on its worker, the other is stored."""
    _, _, cache = on_cluster
    entries, _ = tiny
    here = Path(entries[0].dataset).parent
    monkeypatch.chdir(here)
    relative = zoo.Entry(entries[0].config, "demos.npz", 5)
    with pytest.raises(RuntimeError, match=r"1 of 2 policies failed") as failed:
        zoo.prepare([relative, entries[1]], progress=False)
    assert f"task 0 ({relative.label}) failed: FileNotFoundError: demos.npz: no such file" in str(
        failed.value
    )
    names = [p.name for p in cache.iterdir()]
    assert len(names) == 1 and names[0].startswith("mip-")


def test_stored_results_leave_the_old_file_or_the_new_one(tmp_path, monkeypatch):
    target = tmp_path / "a.pt"
    cluster.store({"a.pt": b"old"}, tmp_path)

    def crash(src, dst):
        raise OSError("disk gone")

    monkeypatch.setattr(os, "replace", crash)
    with pytest.raises(OSError, match="disk gone"):
        cluster.store({"a.pt": b"new bytes"}, tmp_path)
    assert target.read_bytes() == b"old" and [p.name for p in tmp_path.iterdir()] == ["a.pt"]
    monkeypatch.undo()
    cluster.store({"a.pt": b"new bytes"}, tmp_path)
    assert target.read_bytes() == b"new bytes"


def test_scheduler_errors_are_one_line_and_exit_2(monkeypatch, capsys):
    monkeypatch.setitem(sys.modules, "dask.distributed", None)  # as if not installed
    with pytest.raises(SystemExit) as exited:
        cluster.use_scheduler("tcp://127.0.0.1:1", "python -m toyexp")
    assert exited.value.code == 2
    err = capsys.readouterr().err
    assert err == "python -m toyexp: error: --scheduler needs dask.distributed: " \
        "pip install -e .[cluster]\n"  # fmt: skip
    monkeypatch.undo()
    monkeypatch.setattr(cluster, "TIMEOUT", 1.0)
    with pytest.raises(SystemExit) as exited:
        cluster.use_scheduler("tcp://127.0.0.1:1", "python -m minipusht")
    assert exited.value.code == 2
    err = capsys.readouterr().err
    assert err.startswith("python -m minipusht: error: no dask scheduler at tcp://127.0.0.1:1")
    assert err.count("\n") == 1


def test_scheduler_is_offered_only_where_results_come_back(capsys):
    """recipe trains inside its own tasks, train and eval run in process: none of them takes
    --scheduler (argparse refuses it, exit 2); the zoo and the zoo-backed studies (p1 among
    them: it trains through the zoo) do."""
    from minipusht.__main__ import build_parser

    parser = build_parser()
    for argv in (["recipe"], ["train"], ["eval", "--checkpoint", "x.pt"]):
        with pytest.raises(SystemExit) as exited:
            parser.parse_args([*argv, "--scheduler", "tcp://127.0.0.1:1"])
        assert exited.value.code == 2
    for argv in (["zoo"], ["p1"], ["loss"], ["reduction"]):
        assert parser.parse_args([*argv, "--scheduler", "tcp://h:1"]).scheduler == "tcp://h:1"
