"""Checks for the coursework of ``tutorial/07_closed_loop_analyses.ipynb``: the graded build.

The build is claim A1's measurement written from scratch: the off-manifold norm of a shipped
Push-T policy at perturbed states. ``check_off_manifold`` calls the student's function on states
the notebook never shows (demonstration steps of the grader's own draw, perturbed feasibly by
``probe.perturbed_histories``), for three shipped policies (flow among them, which samples) and
three neighbourhood sizes, and compares each norm with the library's measurement
(``library_norms``: ``probe.nearest`` and ``probe.off_manifold_norm``, the pieces
``minipusht off_manifold`` uses). The answer may not reach those functions (``guard.Against``).
"""

from __future__ import annotations

import functools

import numpy as np
import torch

from .guard import Against, call_without

#: what the build grades against (the answer may not reach it, whatever name it is bound to)
OFF_MANIFOLD = Against(
    "minipusht.policies.probe.off_manifold_norm",
    "minipusht.policies.probe.nearest",
    "minipusht.studies.off_manifold.run",
    "tutorial.checks.closed_loop.library_norms",
    label="probe.off_manifold_norm, probe.nearest, the off_manifold study or the check's reference",
)
#: (shipped policy, k) per case: deterministic ones first, so that a hint about sampling only
#: comes once the rest is right
CASES = (("mip", 4), ("regression", 8), ("flow", 2))
#: the hidden states: demonstration steps of this draw, each perturbed this many times
HIDDEN_SEED, HIDDEN_STEPS, HIDDEN_PERTURB = 31, 10, 3
#: a history counts only when its k-th and (k+1)-th nearest training observation are at least
#: this far apart: the library ranks distances in float32 (``torch.cdist``), an answer may rank
#: them in float64, and a near tie could then pick another neighbour with another chunk
RANK_GAP = 1e-3


@functools.cache
def _hidden():
    """(demos, hidden perturbed histories (B, n_obs, 5), their float64 distances (B, N) to
    every training observation): built once per kernel."""
    from minipusht.policies import probe
    from minipusht.policies.training import DEFAULT_DATA

    demos = probe.Demos.of(DEFAULT_DATA)
    steps = np.random.default_rng(HIDDEN_SEED).choice(len(demos.obs), HIDDEN_STEPS, replace=False)
    perturbed = probe.perturbed_histories(demos, steps, HIDDEN_PERTURB, 0.1, seed=HIDDEN_SEED)
    histories = perturbed["perturbed"].reshape(-1, *perturbed["perturbed"].shape[2:])
    return demos, histories, _distances(demos.encode_histories(histories), demos.obs)


def _distances(query: np.ndarray, base: np.ndarray) -> np.ndarray:
    """``(Q, N)`` float64 Euclidean distances of the rows of ``query (Q, D)`` to ``base (N, D)``."""
    d2 = (query**2).sum(1)[:, None] - 2 * query @ base.T + (base**2).sum(1)[None]
    return np.sqrt(np.maximum(d2, 0.0))


@functools.cache
def _policy(name: str):
    from minipusht.policies import zoo

    return zoo.load(zoo.entry(name))


@functools.cache
def _case(k: int):
    """The hidden histories without a near tie at rank k (``RANK_GAP``), and their demos and
    distances."""
    demos, histories, dist = _hidden()
    order = np.argsort(dist, axis=1, kind="stable")[:, : k + 1]
    ranked = np.take_along_axis(dist, order, axis=1)
    keep = ranked[:, k] - ranked[:, k - 1] > RANK_GAP
    return demos, histories[keep], dist[keep]


def _generator() -> torch.Generator:
    return torch.Generator().manual_seed(HIDDEN_SEED)


def library_norms(policy, demos, histories: np.ndarray, k: int, generator) -> np.ndarray:
    """The library's measurement, as ``minipusht off_manifold`` takes it: ``(B,)`` norms of the
    z-scored predicted chunks from the span of the chunks of the ``k`` nearest training
    observations."""
    from minipusht.policies import probe

    pred = demos.encode_chunks(policy.predict(histories, generator=generator))
    neighbours = probe.nearest(demos.obs, demos.encode_histories(histories), k)
    return probe.off_manifold_norm(pred, demos.chunks[neighbours])


def _residual(pred: np.ndarray, span: np.ndarray, centred: bool = False) -> np.ndarray:
    """Per row, ``pred - A c`` with ``A (D, k)`` the rows of ``span (B, k, D)`` as columns and
    ``c`` least squares (``centred``: the affine hull through the neighbours' mean)."""
    out = []
    for a, rows in zip(pred, span, strict=True):
        if centred:
            mean = rows.mean(0)
            a, rows = a - mean, rows - mean
        coef = np.linalg.lstsq(rows.T, a, rcond=None)[0]
        out.append(a - rows.T @ coef)
    return np.array(out)


def _diagnose(got: np.ndarray, policy, demos, histories, dist, k: int) -> str:
    """Which plausible mistake ``got`` is, as a hint (empty when it is none of them)."""
    raw = policy.predict(histories, generator=_generator())
    pred = demos.encode_chunks(raw)
    near = np.argsort(dist, axis=1, kind="stable")[:, :k]
    span = demos.chunks[near]
    residual = np.linalg.norm(_residual(pred, span), axis=1)
    pixels = demos.steps["chunks"][near].reshape(*near.shape, -1)
    flat_states = demos.steps["histories"].reshape(len(demos.obs), -1)
    by_state = np.argsort(_distances(histories.reshape(len(histories), -1), flat_states), 1)[:, :k]
    mistakes = (
        (np.linalg.norm(pred, axis=1),
         "that is ||pred|| itself: subtract the part of the prediction that lies in the span of "
         "the neighbours' chunks (least squares) and return the norm of what is left"),
        (np.linalg.norm(pred - _residual(pred, span), axis=1),
         "that is the norm of the projection, the part on the manifold; return the norm of the "
         "residual pred - A c"),
        (residual / np.linalg.norm(pred, axis=1),
         "do not divide by ||pred||: the study reports the residual's norm itself"),
        (np.linalg.norm(_residual(raw.reshape(len(raw), -1), pixels), axis=1),
         "measure in the z-scored units the training chunks are stored in (demos.chunks, and "
         "demos.encode_chunks for the prediction), not in pixels"),
        (np.linalg.norm(_residual(raw.reshape(len(raw), -1), span), axis=1),
         "the prediction is in pixels and the neighbours' chunks are z-scored: encode the "
         "prediction with demos.encode_chunks"),
        (np.linalg.norm(_residual(pred, demos.chunks[by_state]), axis=1),
         "find the neighbours by the normalised observation, demos.encode_histories(histories) "
         "among demos.obs, not by the raw states (pixels and radians on one scale)"),
        (np.linalg.norm(_residual(pred, span, centred=True), axis=1),
         "the span through the origin, min over c of ||pred - A c||: do not subtract the "
         "neighbours' mean (that is the affine hull, one dimension fewer)"),
    )  # fmt: skip
    for value, hint in mistakes:
        if np.allclose(got, value, rtol=1e-4, atol=1e-8):
            return hint
    return ""


def check_off_manifold(student_off_manifold) -> None:
    """``student_off_manifold(policy, demos, histories (B, n_obs, 5), k, generator)`` -> ``(B,)``:
    per history, the norm of the policy's predicted chunk (``policy.predict(histories,
    generator=generator)``, z-scored) minus its least-squares projection onto the span of the
    z-scored chunks demonstrated at the ``k`` training steps whose normalised observations
    (``demos.obs``) are nearest to the history's (``demos.encode_histories``). Graded on hidden
    perturbed states against ``library_norms``, for the shipped MIP, regression and flow."""
    for name, k in CASES:
        demos, histories, dist = _case(k)
        policy = _policy(name)
        got = call_without(student_off_manifold, OFF_MANIFOLD, policy, demos, histories, k,
                           _generator(), what="off_manifold")  # fmt: skip
        want = library_norms(policy, demos, histories, k, _generator())
        got = np.asarray(got, dtype=float)
        assert got.shape == want.shape, (
            f"return one norm per history, shape {want.shape}, got {got.shape}"
        )
        # Both sides solve the same float64 least squares on the same batch's predictions: they
        # agree to rounding.
        if np.allclose(got, want, rtol=1e-5, atol=1e-8):
            continue
        hint = _diagnose(got, policy, demos, histories, dist, k)
        if not hint and name == "flow":
            hint = (
                "flow samples: call policy.predict once, on all the histories, with the "
                "generator you are given, so that its draws are the library's"
            )
        row = int(np.argmax(np.abs(got - want)))
        raise AssertionError(
            f"{name}, k = {k}, hidden state {row}: {got[row]:.4f}, the library measures "
            f"{want[row]:.4f}" + (f"; {hint}" if hint else "")
        )
