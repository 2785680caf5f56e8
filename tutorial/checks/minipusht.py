"""Checks for the coursework of ``tutorial/06_minipusht.ipynb``.

The exercises grade one piece each: the chunked samples, the receding-horizon rollout (action
by action against ``evaluate``), and for notebook 07 the off-manifold norm and the
finite-difference constant. The Push-T lab (``check_pusht_lab``) puts the student's pieces
together: their MIP loss and sampler of notebook 01 train the recipe's network on the shipped
demonstrations through ``toyexp.gcp.train.fit`` (``train_lab``), and their rollout runs the trained
policy on hidden reset states (``minipusht.data.grading_reset_seeds``), where it must score at
least ``PASS_SCORE``. Under the tiny budget (``tutorial.checks.quick()``) the lab checks the
machinery and grades no score.
"""

import time
from dataclasses import dataclass

import gymnasium as gym
import numpy as np
import torch
from tqdm.auto import tqdm

from minipusht import ENV_ID, data
from minipusht.policies.chunk import ChunkPolicy, TrainConfig, make_samples
from minipusht.policies.evaluation import BLOCK, evaluate
from minipusht.policies.training import DEFAULT_DATA, load_policy, training_data
from minipusht.studies import common
from toyexp.gcp import objectives
from toyexp.gcp.train import fit

from . import QUICK_ENV, quick
from . import objectives as objective_checks
from .guard import Against, call_without
from .objectives import LAB, _as_objective

#: what each check grades against (the answer may not reach it: ``guard.call_without``)
MAKE_SAMPLES = Against(
    "minipusht.policies.chunk.make_samples", "minipusht.policies.chunk.chunk_indices"
)
#: minipusht's closed loops (``minipusht.evaluate`` is the first)
ROLLOUT = Against("minipusht.policies.evaluation.evaluate", "minipusht.studies.common.rollout")
#: the lab's rollout, run with the student's sampler inside: the closed loops and, as in the
#: labs of notebook 01, every library objective and the objectives' shared modules
LAB_ROLLOUT = Against(
    *ROLLOUT.functions, *LAB.functions, forbid=LAB.forbid,
    label="minipusht.evaluate, minipusht.studies.common.rollout and the library's objectives",
)  # fmt: skip


def _toy_episode(seed: int, steps: int):
    rng = np.random.default_rng(seed)
    states = rng.uniform(0, 512, (steps, 5))
    actions = rng.uniform(0, 512, (steps, 2))
    return states, actions


def check_chunk_samples(student_chunk_samples) -> None:
    """``student_chunk_samples(states (T, 5), actions (T, 2), n_obs, horizon)`` ->
    ``(obs (T, n_obs, 5), act (T, horizon, 2))``: the state history ending at each step (oldest
    first, the first state repeated before the start) and the next ``horizon`` actions (the last
    action repeated past the end)."""
    for seed, steps, n_obs, horizon in ((0, 5, 2, 3), (1, 12, 3, 16), (2, 1, 2, 4)):
        states, actions = _toy_episode(seed, steps)
        got = call_without(student_chunk_samples, MAKE_SAMPLES, states, actions, n_obs, horizon,
                           what="chunk_samples")  # fmt: skip
        assert isinstance(got, tuple) and len(got) == 2, "return the pair (obs, act)"
        obs, act = (np.asarray(x) for x in got)
        config = TrainConfig(obs="state", n_obs=n_obs, horizon=horizon, action_frame="absolute")
        want_obs, want_act = make_samples([(states, actions)], config)
        assert obs.shape == want_obs.shape, f"obs shape {obs.shape} != {want_obs.shape}"
        assert act.shape == want_act.shape, f"act shape {act.shape} != {want_act.shape}"
        if not np.allclose(obs, want_obs):
            if np.allclose(obs, want_obs[:, ::-1]):
                raise AssertionError("history order: oldest first, the current state last")
            raise AssertionError("obs: pad the start by repeating the first state")
        assert np.allclose(act, want_act), "act: actions t .. t + horizon - 1, last one repeated"


class _Recorder(gym.Wrapper):
    """The env a student's rollout is given: it records the reset seeds, every action executed
    and its reward, and refuses a step after the episode has ended."""

    def __init__(self, env):
        super().__init__(env)
        self.actions, self.rewards, self.resets, self.ended = [], [], [], None

    def reset(self, *, seed=None, options=None):
        self.resets.append(seed)
        self.ended = None
        return self.env.reset(seed=seed, options=options)

    def step(self, action):
        assert self.ended is None, (
            f"the env was stepped after the episode was {self.ended}: stop at terminated or "
            "truncated"
        )
        self.actions.append(np.array(action, dtype=float))
        out = self.env.step(action)
        self.rewards.append(float(out[1]))
        if out[2] or out[3]:
            self.ended = "terminated" if out[2] else "truncated"
        return out


class _Overshoot:
    """``policy`` with every planned action pushed 3x as far from the table's centre, so that
    many leave [0, 512]: a rollout that does not clip then executes other actions."""

    def __init__(self, policy):
        self._policy = policy

    def __getattr__(self, name):
        return getattr(self._policy, name)

    def predict(self, *args, **kwargs):
        return 256.0 + 3.0 * (self._policy.predict(*args, **kwargs) - 256.0)


class _Planned:
    """``policy`` with the network called on ``BLOCK`` rows, the history's padded with copies
    of its last row, as ``evaluate`` calls it (``evaluation.plan``, which the answer may not
    reach: a row's float rounding can differ between a batch of one and a block), so that a
    correct rollout executes exactly the library's actions (``policy`` is deterministic)."""

    def __init__(self, policy):
        self._policy = policy

    def __getattr__(self, name):
        return getattr(self._policy, name)

    def predict(self, history, *, nfe=None, noise=None, generator=None):
        history = np.asarray(history)
        pad = max(BLOCK - len(history), 0)
        block = np.concatenate([history, np.repeat(history[-1:], pad, axis=0)])
        return self._policy.predict(block, nfe=nfe, noise=noise)[: len(history)]


def check_rollout(student_rollout, policy) -> None:
    """``student_rollout(policy, env, reset_seed, n_action)`` -> ``(success, steps)`` for one
    closed-loop episode: re-plan every ``n_action`` steps from the last ``n_obs`` states, execute
    the first ``n_action`` actions of the chunk (clipped to [0, 512]), stop when the episode ends.
    The actions it executes on ``env`` are compared one by one with those of
    ``minipusht.policies.evaluation.evaluate`` on the same initial state, also for a policy whose
    plans overshoot the table (``policy`` must be deterministic: regression or MIP)."""
    cases = ((policy, 11, 8), (policy, 12, 4), (_Overshoot(policy), 13, 8))
    for planner, reset_seed, n_action in cases:
        env = _Recorder(gym.make(ENV_ID))
        got = call_without(student_rollout, ROLLOUT, _Planned(planner), env, reset_seed,
                           n_action, what="rollout")  # fmt: skip
        env.close()
        assert isinstance(got, tuple) and len(got) == 2, "return (success, steps)"
        success, steps = bool(got[0]), int(got[1])
        assert env.actions, "step the env you are given (env.step), one action at a time"
        assert steps == len(env.actions), "steps = the number of env.step calls"
        assert steps <= 300, "the episode is truncated at 300 steps"
        executed = np.array(env.actions)
        assert ((executed >= 0) & (executed <= 512)).all(), (
            "clip every executed action to [0, 512]: the env does not, and a plan can leave the "
            "table"
        )
        want = evaluate(
            planner, 1, seed=0, n_action=n_action, reset_seeds=[reset_seed], progress=False,
            trajectories=True,
        )  # fmt: skip
        want_actions = np.asarray(want["actions"][0])
        assert steps == len(want_actions), (
            f"reset seed {reset_seed}, n_action {n_action}: {steps} steps, the library took "
            f"{len(want_actions)}; check the history update (append the newest state, drop the "
            "oldest) and that you re-plan after n_action steps"
        )
        assert np.allclose(executed, want_actions, atol=1e-4), (
            f"reset seed {reset_seed}, n_action {n_action}: the executed actions differ from the "
            "library's; plan from the last n_obs states (oldest first) and execute the chunk's "
            "first n_action actions in order"
        )
        assert success == bool(want["successes"][0]), "success = terminated (coverage > 0.95)"


# --- the Push-T lab: the student's MIP pushes the T ---------------------------------------

#: the lab passes at this mean max reward over the hidden states (the reference answer's score
#: at the full budget is in the notebook's text: measured, not assumed)
PASS_SCORE = 0.80


@dataclass(frozen=True)
class LabBudget:
    """How long the Push-T lab trains and how much it evaluates. ``steps``: ``fit``'s gradient
    steps (every other option is ``TrainConfig``'s recipe); ``episodes``: hidden reset states
    the score is measured on; ``max_steps``: env steps per episode (300 is the task's limit);
    ``graded``: whether the score must reach ``PASS_SCORE``."""

    steps: int
    episodes: int
    max_steps: int
    graded: bool


#: the lab as set (its minutes on one core are measured in the notebook's text)
FULL_LAB = LabBudget(steps=9000, episodes=100, max_steps=300, graded=True)
#: the test suite's (``quick()``): enough steps for the loss to fall, two short episodes
QUICK_LAB = LabBudget(steps=20, episodes=2, max_steps=40, graded=False)


def lab_budget() -> LabBudget:
    """``QUICK_LAB`` when ``tutorial.checks.quick()`` (``TUTORIAL_QUICK=1``), else ``FULL_LAB``."""
    return QUICK_LAB if quick() else FULL_LAB


def train_lab(
    student_loss, student_sample, steps: int, seed: int = 0, progress: bool = True
) -> tuple[ChunkPolicy, list[float]]:
    """The lab's given part: the recipe's chunked, normalised samples of the shipped
    demonstrations (``training.training_data``) and its network (``ChunkPolicy.build_net`` of
    ``TrainConfig(steps=steps)``), trained by ``toyexp.gcp.train.fit`` with ``student_loss``
    ``(net, obs, act, generator) -> scalar``. The policy reads the network out with
    ``student_sample(net, obs, act_shape)``, behind the recipe's normalisers and block frame.

    Returns (the policy, the training loss at every step)."""
    config = TrainConfig(steps=steps)
    (obs, act), (obs_norm, act_norm) = training_data(config, data.load(DEFAULT_DATA))
    objective = _as_objective("my_mip", student_loss)
    objective.sample = lambda net, o, act_shape, **_: student_sample(net, o, act_shape)
    torch.manual_seed(seed)
    net = ChunkPolicy.build_net(config)
    history = fit(objective, net, (obs, act), config.optim(), seed=seed, progress=progress)
    policy = ChunkPolicy(config, net, obs_norm, act_norm)
    policy.objective = objective  # its predict calls the student's sampler, not the library's
    return policy, history


def _check_readout(student_sample, policy: ChunkPolicy) -> None:
    """The student's sampler on the trained network, from real states: the chunk's shape, and
    MIP's inference rule (the library's read-out of the same network)."""
    env = gym.make(ENV_ID)
    states = np.stack([env.reset(seed=s)[0] for s in (11, 12, 13)])
    env.close()
    obs = policy.encode_history(np.repeat(states[:, None], policy.n_obs, axis=1))
    shape = (policy.horizon, 2)
    want = objectives.get("mip").sample(policy.net, obs, shape)
    got = call_without(student_sample, LAB, policy.net, obs, shape, what="my_mip_sample")
    assert tuple(got.shape) == (3, *shape), (
        f"on the Push-T network my_mip_sample returns {tuple(got.shape)}, not (3, {shape[0]}, 2): "
        "one chunk (act_shape) per observation"
    )
    assert torch.allclose(got, want, atol=1e-5), (
        "on the trained Push-T network your read-out is not pi(o, t* pi(o, 0, 0), t*)"
    )


def _hidden_episodes(student_rollout, policy: ChunkPolicy, budget: LabBudget):
    """(max reward, success) of each hidden episode, arrays ``(episodes,)``, run by
    ``student_rollout`` on an env that records it (the student's return value is checked
    against the record, not trusted)."""
    n_action = common.n_action(policy)
    seeds = data.grading_reset_seeds(0, budget.episodes)
    best, successes = [], []
    for reset_seed in tqdm(seeds, desc="hidden states", disable=not budget.graded):
        env = _Recorder(gym.make(ENV_ID, max_episode_steps=budget.max_steps))
        got = call_without(student_rollout, LAB_ROLLOUT, policy, env, reset_seed, n_action,
                           what="rollout")  # fmt: skip
        env.close()
        assert env.resets == [reset_seed], (
            f"reset the env once, with the reset_seed given ({reset_seed}); got {env.resets}"
        )
        assert isinstance(got, tuple) and len(got) == 2, "return (success, steps)"
        assert int(got[1]) == len(env.actions) and env.ended is not None, (
            "run the episode to its end and return steps = the number of env.step calls"
        )
        assert bool(got[0]) == (env.ended == "terminated"), "success = terminated"
        best.append(max(env.rewards))
        successes.append(env.ended == "terminated")
    return np.array(best), np.array(successes)


def check_pusht_lab(
    student_loss, student_sample, student_rollout, budget: LabBudget | None = None
) -> None:
    """The Push-T lab: ``student_loss`` and ``student_sample`` (notebook 01's MIP lab
    signatures) train the recipe's network (``train_lab``) and ``student_rollout`` (exercise
    2's) runs it on ``budget.episodes`` hidden reset states, re-planning every
    ``studies.common.n_action`` actions (half the chunk, 8); the mean max reward must reach
    ``PASS_SCORE``.

    In order, each failing with its hint: the loss and the sampler on random inputs
    (``check_mip_loss``, ``check_mip_sample``); the rollout action by action against
    ``evaluate`` on the shipped MIP policy (``check_rollout``); training, whose loss must fall
    (first tenth of the steps against the last); the read-out of the trained network; the
    hidden episodes. Every answer runs under ``call_without`` (``LAB``, ``LAB_ROLLOUT``).
    ``budget`` defaults to ``lab_budget()``: under the tiny one the score is printed, not
    graded."""
    budget = lab_budget() if budget is None else budget
    objective_checks.check_mip_loss(student_loss)
    objective_checks.check_mip_sample(student_sample)
    check_rollout(student_rollout, load_policy("mip"))
    start = time.perf_counter()
    policy, history = call_without(train_lab, LAB, student_loss, student_sample, budget.steps,
                                   0, budget.graded, what="training with my_mip_loss")  # fmt: skip
    train_seconds = time.perf_counter() - start
    k = max(len(history) // 10, 1)
    first, last = float(np.mean(history[:k])), float(np.mean(history[-k:]))
    # A loss that trains falls several-fold within the tiny budget's steps already (its printed
    # loss line); one that gives no gradient stays within the batches' noise of where it began.
    assert last < first / 2, (
        f"training did not lower the loss ({first:.4f} over the first {k} steps, {last:.4f} over "
        f"the last {k}): your loss must give the network a gradient through both passes"
    )
    _check_readout(student_sample, policy)
    start = time.perf_counter()
    scores, successes = _hidden_episodes(student_rollout, policy, budget)
    score = float(scores.mean())
    print(f"Push-T lab: {budget.steps} steps of fit in {train_seconds:.0f} s, loss {first:.4f} -> "
          f"{last:.4f}; score {score:.3f} on {len(scores)} hidden states, success "
          f"{successes.mean():.2f} ({time.perf_counter() - start:.0f} s)")  # fmt: skip
    if not budget.graded:
        print(f"score not graded: the tiny budget ({QUICK_ENV}=1) checks the shapes, that the "
              "rollout is yours and that the loss falls, not the score")  # fmt: skip
        return
    assert score >= PASS_SCORE, (
        f"your policy scores {score:.3f} on the hidden states, below {PASS_SCORE}: with a loss, a "
        "sampler and a rollout that pass their checks this should not happen; check that the "
        "loss trains both passes on chunks (B, 16, 2) as on single actions"
    )
