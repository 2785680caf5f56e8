"""Measurement tools the Push-T studies share: states, perturbations, norms, projections.

- ``ZScore``: the paper normalises observations and actions by dataset mean and std before
  measuring sensitivities and errors (appendix "Lipschitz Evaluation Method"); the policies'
  own [-1, 1] scaling is an implementation detail of training, so measurements use this one.
- ``critical_states``: the appendix's "states with the highest action ambiguity", made
  concrete: for a demonstration step, the mean distance between its action chunk and the chunks
  of its ``k`` nearest states from *other* demonstrations (same-episode neighbours are the
  adjacent time steps and would always agree). "Nearest" is measured on the z-scored
  block-frame features (``Demos.neighbourhood``: the agent seen from the block, 2 numbers, and
  the goal pose seen from the block, 4), so that the agent and the block both count; on the 18
  keypoint features 16 are the T's corners and the agent would barely matter.
  ``describe_critical_states`` says in pixels and degrees how near the neighbours are and how
  far apart their demonstrated chunks go: the evidence that a chosen state is ambiguous.
- ``perturbed_histories``: the appendix's feasible perturbation: restore a demonstration
  state, execute the expert's action with Gaussian noise (in normalised units) for one step,
  and return the state histories the policy would then see.
- ``off_manifold_norm``: ``min_c || a - A c ||``, the distance of a predicted action chunk from
  the span of the chunks demonstrated at the ``k`` nearest training states (appendix "Manifold
  Adherence Evaluation Method").
"""

from __future__ import annotations

from dataclasses import dataclass

import gymnasium as gym
import numpy as np
import torch

from minipusht import ENV_ID, data
from minipusht.env import reset_state_of
from minipusht.policies.chunk import demo_steps, features

VALIDATION = ("deterministic", 20, 1000)  # (style, episodes, seed): held-out demonstrations


@dataclass
class ZScore:
    """Per-dimension ``(x - mean) / std`` over the last axis (std floored at 1e-6)."""

    mean: np.ndarray
    std: np.ndarray

    @classmethod
    def fit(cls, x: np.ndarray) -> ZScore:
        flat = x.reshape(-1, x.shape[-1])
        return cls(flat.mean(0), np.maximum(flat.std(0), 1e-6))

    def __call__(self, x: np.ndarray) -> np.ndarray:
        return (x - self.mean) / self.std

    def inverse(self, y: np.ndarray) -> np.ndarray:
        return y * self.std + self.mean


@dataclass
class Demos:
    """One dataset's steps with the normalised views the measurements use.

    ``obs (N, n_obs * 18)``: z-scored keypoint histories, flattened; ``chunks (N, H * 2)``:
    z-scored action chunks, flattened; ``steps``: ``chunk.demo_steps`` of the dataset.
    """

    steps: dict[str, np.ndarray]
    obs_z: ZScore
    act_z: ZScore
    obs: np.ndarray
    chunks: np.ndarray

    @classmethod
    def of(cls, dataset, n_obs: int = 2, horizon: int = 16, like: Demos | None = None) -> Demos:
        """``dataset`` is a name, path or ``data.Dataset``; ``like`` reuses its normalisation
        (for validation data measured in the training data's units)."""
        ds = data.load(dataset) if isinstance(dataset, str) else dataset
        steps = demo_steps(ds, n_obs, horizon)
        feats = features(steps["histories"]).reshape(len(steps["t"]), n_obs, -1)
        obs_z = like.obs_z if like else ZScore.fit(feats)
        act_z = like.act_z if like else ZScore.fit(steps["chunks"])
        obs = obs_z(feats).reshape(len(feats), -1)
        chunks = act_z(steps["chunks"]).reshape(len(feats), -1)
        return cls(steps, obs_z, act_z, obs, chunks)

    def neighbourhood(self) -> np.ndarray:
        """``(N, n_obs * 6)``: every step's history as z-scored block-frame features (agent and
        goal pose seen from the block), the space ``critical_states`` finds neighbours in."""
        histories = self.steps["histories"]
        feats = features(histories, "block").reshape(len(histories), histories.shape[1], -1)
        return ZScore.fit(feats)(feats).reshape(len(histories), -1)

    def encode_histories(self, histories: np.ndarray) -> np.ndarray:
        """(..., n_obs, 5) states -> (..., n_obs * 18) normalised observations."""
        z = self.obs_z(features(histories))
        return z.reshape(*histories.shape[:-2], -1)

    def encode_chunks(self, chunks: np.ndarray) -> np.ndarray:
        """(..., H, 2) actions in pixels -> (..., H * 2) normalised."""
        z = self.act_z(chunks)
        return z.reshape(*chunks.shape[:-2], -1)


def validation_demos(train: Demos) -> Demos:
    """Fresh expert demonstrations (``VALIDATION``: style, episodes, seed)
    in ``train``'s normalisation. Their reset seeds are disjoint from the shipped data's."""
    style, episodes, seed = VALIDATION
    ds = data.collect(style, episodes, seed, progress=False)
    return Demos.of(ds, train.steps["histories"].shape[1], train.steps["chunks"].shape[1], train)


def nearest(base: np.ndarray, query: np.ndarray, k: int, exclude=None) -> np.ndarray:
    """Indices ``(Q, k)`` of the ``k`` rows of ``base (N, D)`` nearest (L2) to ``query (Q, D)``.

    ``exclude (Q, N) -> bool`` is called per block of queries (as ``exclude(rows)`` with the
    query row indices) and masks out candidates, e.g. the query's own demonstration.
    """
    base_t = torch.as_tensor(base, dtype=torch.float32)
    out = []
    for start in range(0, len(query), 512):
        rows = np.arange(start, min(start + 512, len(query)))
        d = torch.cdist(torch.as_tensor(query[rows], dtype=torch.float32), base_t)
        if exclude is not None:
            d[torch.as_tensor(exclude(rows))] = float("inf")
        out.append(d.topk(k, largest=False).indices.numpy())
    return np.concatenate(out) if out else np.zeros((0, k), dtype=np.int64)


# A critical state's neighbours must be near in the world: mean agent distance (px), block
# distance (px) and block angle (degrees) over its k neighbours at most these.
NEAR = (10.0, 10.0, 10.0)


def critical_states(
    demos: Demos, n: int = 100, k: int = 5, candidates: int = 5000, seed: int = 0
) -> tuple[np.ndarray, np.ndarray]:
    """(indices of the ``n`` most ambiguous steps, their ambiguity), most ambiguous first.

    Ambiguity of a step = mean L2 distance (normalised units, whole chunk) between its action
    chunk and those of its ``k`` nearest steps (``Demos.neighbourhood``) from other episodes.
    ``candidates`` steps drawn without replacement (``numpy`` generator of ``seed``) are scored;
    only those whose neighbours are within ``NEAR`` count (else a state with no near neighbour
    would look ambiguous merely because its "neighbours" are elsewhere).
    """
    pool = _candidates(demos, candidates, seed)
    hood = neighbourhoods(demos, pool, k)
    near = np.all(np.stack([hood[name] for name in NEAR_COLUMNS], 1) <= NEAR, axis=1)
    order = np.flatnonzero(near)[np.argsort(-hood["ambiguity"][near], kind="stable")][:n]
    return pool[order], hood["ambiguity"][order]


NEAR_COLUMNS = ("neighbour_agent_px", "neighbour_block_px", "neighbour_angle_deg")


def _candidates(demos: Demos, candidates: int, seed: int) -> np.ndarray:
    rng = np.random.default_rng(seed)
    return rng.choice(len(demos.obs), min(candidates, len(demos.obs)), replace=False)


def neighbourhoods(demos: Demos, index: np.ndarray, k: int = 5) -> dict[str, np.ndarray]:
    """Per step of ``index (S,)``: its ``k`` nearest steps from other episodes (``neighbours
    (S, k)``, in ``Demos.neighbourhood``), their ``ambiguity`` (see ``critical_states``), how
    near they are at the latest state (mean agent and block distance in pixels, block angle in
    degrees: ``NEAR_COLUMNS``) and how far apart the demonstrated chunks go
    (``chunk_end_apart_px``: mean distance between the neighbours' and the step's own action at
    the chunk's end), each ``(S,)``."""
    index = np.asarray(index)
    space, episode = demos.neighbourhood(), demos.steps["episode"]
    nb = nearest(
        space, space[index], k, lambda rows: episode[index[rows]][:, None] == episode[None]
    )
    spread = np.linalg.norm(demos.chunks[nb] - demos.chunks[index][:, None], axis=-1).mean(1)
    latest, chunks = demos.steps["histories"][:, -1], demos.steps["chunks"]
    own, near = latest[index][:, None], latest[nb]
    turn = np.abs(np.angle(np.exp(1j * (near[..., 4] - own[..., 4]))))
    return {
        "neighbours": nb,
        "ambiguity": spread,
        "neighbour_agent_px": np.linalg.norm(near[..., :2] - own[..., :2], axis=-1).mean(1),
        "neighbour_block_px": np.linalg.norm(near[..., 2:4] - own[..., 2:4], axis=-1).mean(1),
        "neighbour_angle_deg": np.degrees(turn).mean(1),
        "chunk_end_apart_px": np.linalg.norm(
            chunks[nb, -1] - chunks[index][:, None, -1], axis=-1
        ).mean(1),
    }


def describe_critical_states(
    demos: Demos, index: np.ndarray, k: int = 5, candidates: int = 5000, seed: int = 0
) -> list[dict]:
    """Why each step of ``index`` counts as ambiguous, one row per step: ``neighbourhoods``'
    figures beside the median ambiguity of ``candidates`` random steps (``critical_states``'
    draw): near neighbours whose demonstrated chunks go far apart."""
    typical = float(
        np.median(neighbourhoods(demos, _candidates(demos, candidates, seed), k)["ambiguity"])
    )
    hood = neighbourhoods(demos, index, k)
    columns = ("ambiguity", *NEAR_COLUMNS, "chunk_end_apart_px")
    return [
        {"index": int(i), "median_ambiguity": round(typical, 3)}
        | {c: round(float(hood[c][row]), 3 if c == "ambiguity" else 1) for c in columns}
        for row, i in enumerate(index)
    ]


def perturbed_histories(
    demos: Demos, index: np.ndarray, n_perturb: int = 64, eps: float = 0.1, seed: int = 0
) -> dict[str, np.ndarray]:
    """Feasible perturbations of demonstration steps ``index (S,)``, one env step each.

    From each step's state (restored with ``env.reset_state_of``, at rest), the demonstrated
    action ``a`` is executed (the nominal next state) and so is ``unnormalise(a_bar + eta)`` for
    ``n_perturb`` draws ``eta ~ N(0, eps^2 I)`` in normalised action units (``numpy`` generator
    of ``seed``). Returns ``nominal (S, n_obs, 5)`` and ``perturbed (S, P, n_obs, 5)`` histories
    (the step's state history shifted by the new state), ``eta (S, P, 2)`` and ``action (S, 2)``.
    """
    rng = np.random.default_rng(seed)
    env = gym.make(ENV_ID).unwrapped
    steps = demos.steps
    # The first action of each chunk is the demonstrated action of the step; demos.act_z holds
    # one mean and std per action coordinate (x, y), so eta is in each coordinate's own units.
    act_z = demos.act_z
    nominal, perturbed, etas = [], [], []
    for i in index:
        history, action = steps["histories"][i], steps["chunks"][i, 0]
        start = reset_state_of(history[-1])
        eta = rng.normal(0.0, eps, size=(n_perturb, 2))
        nexts = []
        for a in np.concatenate([action[None], act_z.inverse(act_z(action) + eta)]):
            env.reset(options={"reset_to_state": start})
            obs, *_ = env.step(a)
            nexts.append(np.concatenate([history[1:], obs[None]]))
        nominal.append(nexts[0])
        perturbed.append(np.stack(nexts[1:]))
        etas.append(eta)
    env.close()
    return {
        "nominal": np.stack(nominal),
        "perturbed": np.stack(perturbed),
        "eta": np.stack(etas),
        "action": steps["chunks"][index, 0],
    }


def off_manifold_norm(pred: np.ndarray, neighbours: np.ndarray) -> np.ndarray:
    """``min_c || pred - A c ||`` per row: ``pred (B, D)``, ``neighbours (B, k, D)`` -> ``(B,)``.

    With ``k >= D`` the span is the whole space (for generic chunks) and the norm is 0, so ``k``
    must stay well below ``D`` (a 16 x 2 chunk has D = 32). Neighbours may repeat a chunk (the
    same demonstration step reached twice), which makes ``A`` rank-deficient: the SVD solver
    (``gelsd``) returns the least-squares minimum there, the default QR one (``gelsy``) need not.
    """
    a = torch.as_tensor(neighbours, dtype=torch.float64).transpose(1, 2)  # (B, D, k)
    b = torch.as_tensor(pred, dtype=torch.float64).unsqueeze(-1)  # (B, D, 1)
    coef = torch.linalg.lstsq(a, b, driver="gelsd").solution
    return torch.linalg.vector_norm(b - a @ coef, dim=(1, 2)).numpy()


def validation_mse(policy, demos: Demos, *, nfe=None, noise=None, seed: int = 0) -> float:
    """Mean squared error per action dimension (normalised units) of ``policy``'s chunks on
    ``demos`` (its true state histories), sampling noise from a generator of ``seed``."""
    generator = torch.Generator().manual_seed(seed)
    pred = policy.predict(demos.steps["histories"], nfe=nfe, noise=noise, generator=generator)
    return float(np.mean((demos.encode_chunks(pred) - demos.chunks) ** 2))


def inside_t(states: np.ndarray, points: np.ndarray) -> np.ndarray:
    """Whether ``points (B, K, 2)`` lie inside the T at the block pose of ``states (B, 5)``."""
    from minipusht.env import t_polygons

    out = np.zeros(points.shape[:2], dtype=bool)
    for b, state in enumerate(states):
        for poly in t_polygons(*state[2:5]):  # convex boxes, counter-clockwise or not
            edge = np.roll(poly, -1, axis=0) - poly  # (4, 2)
            rel = points[b][:, None, :] - poly[None]  # (K, 4, 2)
            cross = edge[None, :, 0] * rel[..., 1] - edge[None, :, 1] * rel[..., 0]
            out[b] |= (cross >= 0).all(1) | (cross <= 0).all(1)
    return out
