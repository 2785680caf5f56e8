"""Record reference Push-T trajectories from gym-pusht, for ``tests/test_minipusht_reference.py``.

Made with gym-pusht 0.1.8 on pymunk 6.11.1 (Python 3.11, numpy 2.4.6). Run by hand in a side
virtual environment, never in CI:

    python -m venv /tmp/refvenv && /tmp/refvenv/bin/pip install gym-pusht==0.1.8
    /tmp/refvenv/bin/python tests/data/make_pusht_reference.py

It writes ``tests/data/pusht_reference.npz``: for each episode the ``reset_to_state`` value, the
actions (float64 PD targets), and after the reset and after every step the state observation
[agent x, agent y, block x, block y, block angle mod 2 pi], the coverage, and per step the reward
and the termination flag. The episodes push the block straight, push it off its centre of
gravity so that it turns, press it against each wall and into a corner, and wander with a
seeded random walk that keeps hitting the block, and follow this project's scripted expert
(``minipusht.expert``, run in ``minipusht.env`` to choose the actions, which is why the script
is put on the path) until it has pushed the T onto the goal. The recorded actions are
replayed open loop by the test, so the test needs no controller.
"""

from __future__ import annotations

import argparse
import sys
from importlib.metadata import version
from pathlib import Path

import gym_pusht  # noqa: F401  (registers gym_pusht/PushT-v0)
import gymnasium as gym
import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[2]))  # the repository, for the expert
STEPS = 200


def line(start, end, steps: int = STEPS) -> np.ndarray:
    """(steps, 2) PD targets moving linearly from ``start`` to ``end``, clipped to the workspace."""
    s = np.linspace(0.0, 1.0, steps)[:, None]
    return np.clip((1 - s) * np.asarray(start, float) + s * np.asarray(end, float), 0.0, 512.0)


def episodes(rng: np.random.Generator) -> list[tuple[str, np.ndarray, np.ndarray]]:
    """(name, reset_to_state (5,), actions (STEPS, 2)) for every recorded episode."""
    out = []
    # Straight pushes through the block from four sides.
    for name, agent, end in (
        ("push_up", (256, 450), (256, 150)),
        ("push_right", (120, 300), (420, 300)),
        ("push_down", (256, 120), (256, 420)),
        ("push_left", (420, 360), (120, 360)),
    ):
        out.append((name, np.array([*agent, 256.0, 300.0, 0.3]), line(agent, end)))
    # Off-centre pushes: the block turns.
    for name, agent, end, angle in (
        ("turn_bar_tip", (196, 450), (196, 150), 0.0),
        ("turn_stem", (150, 380), (380, 380), 1.2),
        ("turn_reverse", (330, 120), (300, 420), -2.0),
    ):
        out.append((name, np.array([*agent, 256.0, 300.0, angle]), line(agent, end)))
    # Pressed against each wall, and into a corner (targets beyond the wall are clipped to 512/0).
    for name, agent, block, end in (
        ("wall_left", (300, 260), (110, 250), (-100, 250)),
        ("wall_right", (200, 240), (400, 250), (700, 250)),
        ("wall_top", (260, 320), (256, 110), (256, -100)),
        ("wall_bottom", (250, 150), (256, 380), (256, 700)),
        ("corner", (320, 320), (130, 130), (-100, -100)),
    ):
        out.append((name, np.array([*agent, *block, 0.7]), line(agent, end)))
    # Starting on the goal (terminated from the first step), then pushed off it.
    # reset sets the angle after the position, rotating the T about its centre of gravity (0, 45)
    # in the block frame; this position lands the block origin on the goal (256, 256, pi/4).
    a, cog_y = np.pi / 4 + 0.02, 45.0
    goal_reset = [256.0 - np.sin(a) * cog_y, 256.0 - cog_y + np.cos(a) * cog_y, a]
    out.append(("off_goal", np.array([120.0, 400.0, *goal_reset]), line((120, 400), (330, 190))))
    # Seeded random walks around the block.
    for k in range(4):
        block = rng.uniform(150, 360, size=2)
        agent = block + rng.uniform(-80, 80, size=2)
        steps = rng.normal(0.0, 25.0, size=(STEPS, 2))
        pull = np.zeros(2)
        targets = []
        pos = agent.copy()
        for step in steps:
            pull = block - pos
            pos = np.clip(pos + step + 0.15 * pull, 0.0, 512.0)
            targets.append(pos.copy())
        state = np.array([*agent, *block, rng.uniform(-np.pi, np.pi)])
        out.append((f"random_{k}", state, np.array(targets)))
    # The scripted expert, closed loop, to the goal.
    for k in range(4):
        state = np.array([*rng.uniform(50, 450, size=2), *rng.uniform(150, 350, size=2), 0.0])
        state[4] = rng.uniform(-np.pi, np.pi)
        out.append((f"expert_{k}", state, expert_actions(state)))
    return out


def expert_actions(reset_state: np.ndarray, steps: int = STEPS) -> np.ndarray:
    """(steps, 2) actions of the scripted expert from ``reset_state``; after success it holds."""
    from minipusht.env import PushTEnv
    from minipusht.expert import Expert

    env, expert = PushTEnv(render_mode=None), Expert()
    env.reset(options={"reset_to_state": reset_state})
    expert.reset()
    actions = []
    for _ in range(steps):
        actions.append(np.asarray(expert.act(env), dtype=np.float64))
        if env.step(actions[-1])[2]:
            break
    return np.array(actions + [actions[-1]] * (steps - len(actions)))


def record(reset_state: np.ndarray, actions: np.ndarray) -> dict[str, np.ndarray]:
    """Run one episode in gym-pusht (no early stop on termination) and keep what the test needs."""
    env = gym.make("gym_pusht/PushT-v0", obs_type="state", render_mode="rgb_array")
    obs, _ = env.reset(options={"reset_to_state": reset_state})
    states, coverages = [obs], [env.unwrapped._get_coverage()]
    rewards, terminated = [], []
    for action in actions:
        obs, reward, term, _, info = env.step(action)
        states.append(obs)
        coverages.append(info["coverage"])
        rewards.append(reward)
        terminated.append(term)
    env.close()
    return {
        "states": np.array(states, dtype=np.float64),
        "coverages": np.array(coverages, dtype=np.float64),
        "rewards": np.array(rewards, dtype=np.float64),
        "terminated": np.array(terminated, dtype=bool),
    }


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--out", type=Path, default=Path(__file__).with_name("pusht_reference.npz"))
    parser.add_argument("--seed", type=int, default=0, help="seed of the random-walk episodes")
    args = parser.parse_args()
    eps = episodes(np.random.default_rng(args.seed))
    runs = [record(state, actions) for _, state, actions in eps]
    np.savez_compressed(
        args.out,
        names=np.array([name for name, _, _ in eps]),
        reset_states=np.array([state for _, state, _ in eps]),
        actions=np.array([actions for _, _, actions in eps]),
        **{key: np.array([run[key] for run in runs]) for key in runs[0]},
        versions=np.array([f"gym-pusht {version('gym-pusht')}", f"pymunk {version('pymunk')}"]),
    )
    moved = [float(np.abs(np.diff(r["states"][:, 2:4], axis=0)).sum()) for r in runs]
    print(f"wrote {args.out}: {len(eps)} episodes x {STEPS} steps")
    for (name, _, _), m, run in zip(eps, moved, runs, strict=True):
        print(f"  {name:13s} block path {m:7.1f} px, final coverage {run['coverages'][-1]:.3f}")


if __name__ == "__main__":
    main()
