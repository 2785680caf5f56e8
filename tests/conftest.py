"""Shared test setup.

The tests train many tiny networks; for those one intra-op thread is fastest, and two threads
contending with another busy process can be tens of times slower. (The suite-wide setup, such as
the xdist workers and the notebooks' grouping, is in the repository's top-level conftest.py.)
"""

import os
import shutil
from collections.abc import Callable
from pathlib import Path
from typing import Any

import pytest
import torch

torch.set_num_threads(1)


@pytest.fixture(scope="session")
def expert_demos(tmp_path_factory) -> Callable[..., Path]:
    """``expert_demos(style, episodes=2, seed=3)``: the path of a file of the expert's
    demonstrations, collected once per test process (rolling out the expert is what the tiny
    trainings of many tests would otherwise repeat). Read-only: a test that writes to its
    dataset copies it first (``copy_demos``)."""
    from minipusht import data

    folder = tmp_path_factory.mktemp("expert_demos")
    made: dict[tuple[str, int, int], Path] = {}

    def get(style: str, episodes: int = 2, seed: int = 3) -> Path:
        if (style, episodes, seed) not in made:
            path = folder / f"{style}_n{episodes}_s{seed}.npz"
            data.save(data.collect(style, episodes, seed=seed, progress=False), path)
            made[style, episodes, seed] = path
        return made[style, episodes, seed]

    return get


@pytest.fixture
def copy_demos(expert_demos) -> Callable[..., Path]:
    """``copy_demos(to, style, episodes=2, seed=3)``: ``expert_demos``' file copied to ``to``
    (the same demonstrations as collecting and saving them there)."""

    def copy(to: Path, style: str, episodes: int = 2, seed: int = 3) -> Path:
        to.parent.mkdir(parents=True, exist_ok=True)
        return Path(shutil.copyfile(expert_demos(style, episodes, seed), to))

    return copy


@pytest.fixture
def tiny_demos(tmp_path, monkeypatch, copy_demos):
    """Two demonstrations of the deterministic expert in a temporary file, with the checkpoint
    cache and the shipped checkpoints redirected to empty folders: training from scratch."""
    from minipusht.policies import training

    monkeypatch.setattr(training, "CACHE_DIR", tmp_path / "cache")
    monkeypatch.setattr(training, "SHIPPED_DIR", tmp_path / "shipped")
    return copy_demos(tmp_path / "demos.npz", "deterministic")


@pytest.fixture(scope="session")
def run_once(tmp_path_factory) -> Callable[[str, Callable[[], Any]], Any]:
    """``run_once(key, compute)``: ``compute()``'s result, computed by the first of this run's
    xdist workers to need it and read back (``torch.load``) by the others, so that tests of one
    deterministic measurement can run on both workers without doing it twice (two workers
    asking at the same moment may both compute it). For seeded results only: what ``compute``
    returns must not depend on which worker ran it."""
    base = tmp_path_factory.getbasetemp()  # an xdist worker's is inside the run's own folder
    folder = (base.parent if os.environ.get("PYTEST_XDIST_WORKER") else base) / "run_once"
    folder.mkdir(exist_ok=True)

    def get(key: str, compute: Callable[[], Any]) -> Any:
        path = folder / f"{key}.pt"
        if path.exists():
            return torch.load(path, weights_only=True)
        result = compute()
        partial = path.with_suffix(f".{os.getpid()}.part")
        torch.save(result, partial)
        os.replace(partial, path)  # whole or absent: a worker never reads a half-written file
        return result

    return get
