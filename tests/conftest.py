"""Shared test setup.

The tests train many tiny networks; for those one intra-op thread is fastest, and two threads
contending with another busy process can be tens of times slower.
"""

import pytest
import torch

torch.set_num_threads(1)


@pytest.fixture
def tiny_demos(tmp_path, monkeypatch):
    """Two demonstrations of the deterministic expert in a temporary file, with the checkpoint
    cache and the shipped checkpoints redirected to empty folders: training from scratch."""
    from minipusht import data
    from minipusht.policies import training

    monkeypatch.setattr(training, "CACHE_DIR", tmp_path / "cache")
    monkeypatch.setattr(training, "SHIPPED_DIR", tmp_path / "shipped")
    path = tmp_path / "demos.npz"
    data.save(data.collect("deterministic", 2, seed=3, progress=False), path)
    return path
