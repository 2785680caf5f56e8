"""Demonstrations: collection with the scripted expert, compressed storage, checked loading.

A dataset is one ``.npz`` file (numpy's compressed archive) holding

    states        (T, 5) float64  env state observation before each action
    actions       (T, 2) float64  the action executed (PD target) at each step
    intended      (T, 2) float64  the expert's action before the noisy style's noise (equal
                                  to ``actions`` for the other styles)
    coverage      (T,)   float64  coverage after each step
    episode_ends  (E,)   int64    cumulative step counts: episode e is rows [ends[e-1], ends[e])
    reset_seeds   (E,)   int64    the ``env.reset(seed=...)`` value of each episode
    meta          ()     str      JSON: style, seed, attempts, expert config, env id
    sha256        ()     str      digest of all the arrays above (``content_digest``)

``load`` recomputes the digest and raises ``ValueError`` if it differs (a changed array, a
truncated file). Only successful episodes are kept; the same (style, seed, episodes) always
regenerates identical arrays.
"""

from __future__ import annotations

import hashlib
import io
import json
import re
import time
from dataclasses import asdict, dataclass
from pathlib import Path

import gymnasium as gym
import numpy as np
from tqdm.auto import tqdm

from minipusht import ENV_ID
from minipusht.expert import STYLES, Expert, ExpertConfig, run_episode
from toyexp.plumbing import files

DATA_DIR = Path(__file__).resolve().parent / "data"
ARRAY_KEYS = ("states", "actions", "intended", "coverage", "episode_ends", "reset_seeds", "meta")
# Tags that keep the seed streams of data collection and evaluation apart (3 is the
# deterministic study's own reset stream, ``minipusht.studies.deterministic.DET_STREAM``).
# VALIDATION_STREAM is the one evaluation stream there was before the test stream: the states
# the committed recipe search chose the training recipe on. GRADING_STREAM holds the states the
# Push-T lab of the tutorial is graded on (``tutorial/checks/minipusht.py``): no notebook shows
# them and no result is reported on them, so that a lab answer cannot be tuned to them.
DATA_STREAM, EXPERT_STREAM, VALIDATION_STREAM = 0, 1, 2
TEST_STREAM, SAMPLING_STREAM, GRADING_STREAM = 4, 5, 6


def stream_seed(stream: int, seed: int, index: int) -> int:
    """A 31-bit seed for item ``index`` of a named stream (data resets, expert, evaluation)."""
    return int(np.random.SeedSequence([stream, seed, index]).generate_state(1)[0] >> 1)


@dataclass
class Dataset:
    """Demonstrations in memory; see the module docstring for the arrays."""

    states: np.ndarray
    actions: np.ndarray
    intended: np.ndarray
    coverage: np.ndarray
    episode_ends: np.ndarray
    reset_seeds: np.ndarray
    meta: dict
    sha256: str = ""

    @property
    def n_episodes(self) -> int:
        return len(self.episode_ends)

    def episodes(self, labels: str = "actions"):
        """Yield (states (T_e, 5), actions (T_e, 2)) per episode; ``labels="intended"`` gives
        the expert's noise-free actions instead of the executed ones."""
        actions = {"actions": self.actions, "intended": self.intended}[labels]
        start = 0
        for end in self.episode_ends:
            yield self.states[start:end], actions[start:end]
            start = int(end)


def subset(ds: Dataset, episodes) -> Dataset:
    """The demonstrations ``episodes`` (indices into ``ds``'s episodes, in the order given) as a
    dataset of their own; its ``sha256`` is derived from ``ds``'s and the indices."""
    episodes = [int(e) for e in episodes]
    ends = np.asarray(ds.episode_ends, dtype=np.int64)
    starts = np.concatenate([[0], ends[:-1]])
    rows = np.concatenate([np.arange(starts[e], ends[e]) for e in episodes])
    lengths = ends[episodes] - starts[episodes]
    digest = hashlib.sha256(f"{ds.sha256}:{episodes}".encode()).hexdigest()
    return Dataset(
        states=ds.states[rows], actions=ds.actions[rows], intended=ds.intended[rows],
        coverage=ds.coverage[rows], episode_ends=np.cumsum(lengths),
        reset_seeds=np.asarray(ds.reset_seeds)[episodes], meta=ds.meta | {"subset_of": ds.sha256},
        sha256=digest,
    )  # fmt: skip


def _arrays(ds: Dataset) -> dict[str, np.ndarray]:
    return {
        "states": np.ascontiguousarray(ds.states, dtype=np.float64),
        "actions": np.ascontiguousarray(ds.actions, dtype=np.float64),
        "intended": np.ascontiguousarray(ds.intended, dtype=np.float64),
        "coverage": np.ascontiguousarray(ds.coverage, dtype=np.float64),
        "episode_ends": np.ascontiguousarray(ds.episode_ends, dtype=np.int64),
        "reset_seeds": np.ascontiguousarray(ds.reset_seeds, dtype=np.int64),
        "meta": np.array(json.dumps(ds.meta, sort_keys=True)),
    }


def content_digest(arrays: dict[str, np.ndarray]) -> str:
    """sha256 over each array's name, dtype, shape and bytes, in ``ARRAY_KEYS`` order."""
    h = hashlib.sha256()
    for key in ARRAY_KEYS:
        a = np.ascontiguousarray(arrays[key])
        h.update(f"{key}|{a.dtype.str}|{a.shape}|".encode())
        h.update(a.tobytes())
    return h.hexdigest()


def save(ds: Dataset, path: str | Path) -> str:
    """Write ``ds`` compressed to ``path``; returns the content digest stored with it."""
    arrays = _arrays(ds)
    digest = content_digest(arrays)
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    buffer = io.BytesIO()
    np.savez_compressed(buffer, sha256=np.array(digest), **arrays)
    files.write_bytes(path, buffer.getvalue())  # written whole, then renamed
    ds.sha256 = digest
    return digest


NAME = re.compile(r"(?P<style>[a-z_]+)_s(?P<seed>\d+)_n(?P<episodes>\d+)")


def _larger_shipped(name: str) -> tuple[Path, int] | None:
    """(path, n) of a shipped ``style_sSEED_nM`` with M > n for a ``default_name`` ``name``."""
    match = NAME.fullmatch(str(name))
    if match is None:
        return None
    stem = f"{match['style']}_s{match['seed']}_n"
    for path in sorted(DATA_DIR.glob(f"{stem}*.npz")):
        if int(path.stem[len(stem) :]) > int(match["episodes"]):
            return path, int(match["episodes"])
    return None


def resolve(name_or_path: str | Path) -> Path:
    """A dataset path: an existing file, a shipped dataset's name (``deterministic``...), or
    the name of a prefix of a larger shipped one (``load`` derives it)."""
    path = Path(name_or_path)
    if path.suffix == ".npz" or path.exists():
        return path
    shipped = sorted(p.stem for p in DATA_DIR.glob("*.npz"))
    candidate = DATA_DIR / f"{name_or_path}.npz"
    if not candidate.exists():
        larger = _larger_shipped(str(name_or_path))
        if larger is not None:
            return larger[0]
        raise FileNotFoundError(f"no dataset {name_or_path!r}; shipped: {', '.join(shipped)}")
    return candidate


def prefix(ds: Dataset, episodes: int) -> Dataset:
    """The first ``episodes`` demonstrations of ``ds``: what ``collect`` with the same style,
    seed and ``episodes`` writes, bit for bit (collection is sequential over one seed stream),
    including ``meta["attempts"]``, recovered from the last kept episode's reset seed."""
    if not 0 < episodes <= ds.n_episodes:
        raise ValueError(f"need 1..{ds.n_episodes} episodes, got {episodes}")
    end = int(ds.episode_ends[episodes - 1])
    last_seed = int(ds.reset_seeds[episodes - 1])
    attempts = next(
        i + 1
        for i in range(ds.meta["attempts"])
        if stream_seed(DATA_STREAM, ds.meta["seed"], i) == last_seed
    )
    out = Dataset(
        states=ds.states[:end],
        actions=ds.actions[:end],
        intended=ds.intended[:end],
        coverage=ds.coverage[:end],
        episode_ends=ds.episode_ends[:episodes],
        reset_seeds=ds.reset_seeds[:episodes],
        meta=ds.meta | {"episodes": episodes, "attempts": attempts},
    )
    out.sha256 = content_digest(_arrays(out))
    return out


def regenerate_hint(path: str | Path) -> str:
    """How to remake the dataset file ``path``: the ``collect`` command its name implies."""
    match = NAME.fullmatch(Path(path).stem)
    if match is None:
        return "write it again with `python -m minipusht collect --out PATH ...`"
    return (
        f"regenerate it with `python -m minipusht collect --style {match['style']} "
        f"--seed {match['seed']} --episodes {match['episodes']} --out {path}`"
    )


def load(name_or_path: str | Path) -> Dataset:
    """Load and verify a dataset (``ValueError`` if the stored checksum does not match).

    A missing ``style_sSEED_nN`` that is a prefix of a larger shipped dataset of the same style
    and seed is derived from it (``prefix``): ``deterministic_s0_n200`` is the first 200
    episodes of ``deterministic_s0_n1000``.
    """
    larger = None if Path(name_or_path).exists() else _larger_shipped(str(name_or_path))
    if larger is not None and not (DATA_DIR / f"{name_or_path}.npz").exists():
        return prefix(load(larger[0]), larger[1])
    path = resolve(name_or_path)
    fix = regenerate_hint(path)
    try:  # empty, truncated, not an .npz, or not one of ours: one line with the fix
        arrays = files.read_npz(path, (*ARRAY_KEYS, "sha256"), fix)
    except files.UnreadableFile as error:
        raise files.UnreadableFile(
            path,
            f"not a minipusht dataset (expected an .npz written by `python -m minipusht collect` "
            f"with arrays {', '.join(ARRAY_KEYS)} and sha256): {error.reason}",
            fix,
        ) from None
    stored = str(arrays.pop("sha256"))
    digest = content_digest(arrays)
    if digest != stored:
        raise files.UnreadableFile(
            path, f"checksum mismatch (stored {stored[:12]}, data {digest[:12]})", fix
        )
    return Dataset(
        states=arrays["states"],
        actions=arrays["actions"],
        intended=arrays["intended"],
        coverage=arrays["coverage"],
        episode_ends=arrays["episode_ends"],
        reset_seeds=arrays["reset_seeds"],
        meta=json.loads(str(arrays["meta"])),
        sha256=digest,
    )


def collect(
    style: str,
    episodes: int,
    seed: int,
    *,
    max_attempts: int | None = None,
    config: ExpertConfig | None = None,
    progress: bool = True,
) -> Dataset:
    """Roll out the expert until ``episodes`` successful demonstrations are gathered.

    Attempt ``i`` resets the env with ``stream_seed(DATA_STREAM, seed, i)`` and seeds the
    expert with ``stream_seed(EXPERT_STREAM, seed, i)``; failed attempts are dropped.
    Raises ``RuntimeError`` if ``max_attempts`` (default ``2 * episodes + 10``) run out.
    """
    if style not in STYLES:
        raise ValueError(f"style must be one of {STYLES}, got {style!r}")
    max_attempts = 2 * episodes + 10 if max_attempts is None else max_attempts
    env = gym.make(ENV_ID)
    expert = Expert(style, seed=0, config=config)
    kept, seeds, attempts = [], [], 0
    bar = tqdm(total=episodes, desc=f"collect {style}", disable=not progress)
    while len(kept) < episodes:
        if attempts >= max_attempts:
            raise RuntimeError(f"only {len(kept)} successes in {attempts} attempts")
        reset_seed = stream_seed(DATA_STREAM, seed, attempts)
        expert.reset(seed=stream_seed(EXPERT_STREAM, seed, attempts))
        attempts += 1
        episode = run_episode(env, expert, seed=reset_seed)
        if episode["success"]:
            kept.append(episode)
            seeds.append(reset_seed)
            bar.update(1)
        bar.set_postfix(success=f"{len(kept)}/{attempts}")
    bar.close()
    env.close()
    lengths = np.array([ep["steps"] for ep in kept])
    meta = {
        "env_id": ENV_ID,
        "style": style,
        "seed": seed,
        "episodes": episodes,
        "attempts": attempts,
        "expert_config": asdict(config or ExpertConfig()),
    }
    return Dataset(
        states=np.concatenate([ep["obs"][:-1] for ep in kept]),
        actions=np.concatenate([ep["actions"] for ep in kept]),
        intended=np.concatenate([ep["intended"] for ep in kept]),
        coverage=np.concatenate([ep["coverage"] for ep in kept]),
        episode_ends=np.cumsum(lengths),
        reset_seeds=np.array(seeds),
        meta=meta,
    )


def default_name(style: str, seed: int, episodes: int) -> str:
    return f"{style}_s{seed}_n{episodes}"


def validation_reset_seeds(seed: int, episodes: int) -> list[int]:
    """Reset seeds of validation episode 0..episodes-1: the states on which settings are chosen
    (the recipe search, any best-of); never those of a reported number. Until the test stream
    existed, every closed-loop table was also measured on them (as ``eval_reset_seeds``)."""
    return [stream_seed(VALIDATION_STREAM, seed, i) for i in range(episodes)]


def test_reset_seeds(seed: int, episodes: int) -> list[int]:
    """Reset seeds of test episode 0..episodes-1: the states of every reported closed-loop
    number (``evaluation.evaluate``'s default), disjoint from the validation and demonstration
    streams (``tests/test_minipusht_evaluation.py``)."""
    return [stream_seed(TEST_STREAM, seed, i) for i in range(episodes)]


def grading_reset_seeds(seed: int, episodes: int) -> list[int]:
    """Reset seeds of graded episode 0..episodes-1: the hidden states of the tutorial's Push-T
    lab (``GRADING_STREAM``), disjoint from every other stream."""
    return [stream_seed(GRADING_STREAM, seed, i) for i in range(episodes)]


def expert_success(style: str, episodes: int = 100, seed: int = 0, progress: bool = True) -> dict:
    """The expert's success rate from the test initial states ``test_reset_seeds(seed)``.

    Returns dict with ``success`` (fraction), ``mean_steps``, ``seconds_per_episode``, and
    ``failed_seeds`` (reset seeds of the failures).
    """
    env = gym.make(ENV_ID)
    expert = Expert(style, seed=0)
    successes, steps, failed = 0, [], []
    start = time.perf_counter()
    seeds = test_reset_seeds(seed, episodes)
    for i, reset_seed in enumerate(tqdm(seeds, desc=f"expert {style}", disable=not progress)):
        expert.reset(seed=stream_seed(EXPERT_STREAM, seed, i))
        episode = run_episode(env, expert, seed=reset_seed)
        successes += episode["success"]
        steps.append(episode["steps"])
        if not episode["success"]:
            failed.append(reset_seed)
    env.close()
    return {
        "success": successes / episodes,
        "mean_steps": float(np.mean(steps)),
        "seconds_per_episode": (time.perf_counter() - start) / episodes,
        "failed_seeds": failed,
    }
