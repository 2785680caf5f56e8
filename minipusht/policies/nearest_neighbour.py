"""A VINN-style nearest-neighbour policy: no network, the demonstrations are the policy.

policy = NearestNeighbourPolicy(probe.Demos.of("deterministic_s0_n1000", horizon=16))
result = evaluate(policy, episodes=100)
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from minipusht.policies import probe


@dataclass
class NearestNeighbourPolicy:
    """The softmax(-distance)-weighted mean of the action chunks of the ``k`` nearest
    demonstration steps (normalised observation histories, L2). A ``policies.Policy``: its
    history length and chunk length are those of ``demos``."""

    demos: probe.Demos
    k: int = 5

    @property
    def n_obs(self) -> int:
        return self.demos.steps["histories"].shape[1]

    @property
    def horizon(self) -> int:
        return self.demos.steps["chunks"].shape[1]

    @property
    def name(self) -> str:
        return "knn"

    def predict(self, history, *, nfe=None, noise=None, generator=None) -> np.ndarray:
        query = self.demos.encode_histories(np.asarray(history))
        index = probe.nearest(self.demos.obs, query, self.k)
        dist = np.linalg.norm(self.demos.obs[index] - query[:, None], axis=-1)
        w = np.exp(-(dist - dist.min(1, keepdims=True)))
        w /= w.sum(1, keepdims=True)
        return np.einsum("bk,bkhd->bhd", w, self.demos.steps["chunks"][index])
