"""The Push-T policy library: what every study builds on.

- ``chunk``: ``TrainConfig``, observation features, normalisers and ``ChunkPolicy`` (any toyexp
  objective behind one observation/action wrapper);
- ``training``: ``train`` with its checkpoint cache (shipped and cached checkpoints, keyed by
  config, dataset and seed) and ``load_policy``;
- ``evaluation``: closed-loop ``evaluate`` (all episodes batched) and ``open_loop_error``;
- ``render``: filmstrips and GIFs of recorded rollouts;
- ``zoo``: every policy the studies use, named once, trained once;
- ``probe``: the shared measurements (critical states, feasible perturbations, off-manifold
  norm, held-out demonstrations);
- ``nearest_neighbour``: a VINN-style policy that looks its chunks up in the demonstrations.

``Policy`` below is what evaluation needs of a policy; ``ChunkPolicy``, the nearest-neighbour
policy and the studies' wrappers around a ``ChunkPolicy`` all satisfy it.
"""

from __future__ import annotations

from typing import Protocol, runtime_checkable

import numpy as np


@runtime_checkable
class Policy(Protocol):
    """Maps env state histories to action chunks; all that ``evaluation.evaluate`` uses.

    ``n_obs``: states in the history it is given; ``horizon``: actions per chunk; ``name``:
    how progress bars call it.
    """

    @property
    def n_obs(self) -> int: ...

    @property
    def horizon(self) -> int: ...

    @property
    def name(self) -> str: ...

    def predict(
        self, state_history: np.ndarray, *, nfe=None, noise=None, generator=None
    ) -> np.ndarray:
        """(B, n_obs, 5) env states (oldest first) -> (B, horizon, 2) actions in pixels;
        ``nfe``, ``noise`` and ``generator`` are sampling options a policy may ignore."""
        ...
