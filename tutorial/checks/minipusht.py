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
OFF_MANIFOLD = Against("minipusht.policies.probe.off_manifold_norm")
FINITE_DIFFERENCE = Against("minipusht.studies.lipschitz.finite_difference_constant")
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


def check_off_manifold_norm(student_off_manifold_norm) -> None:
    """``student_off_manifold_norm(pred (B, D), neighbours (B, k, D))`` -> ``(B,)``: the distance
    ``min_c ||pred - A c||`` of each prediction from the span of its ``k`` neighbour actions."""
    from minipusht.policies.probe import off_manifold_norm

    rng = np.random.default_rng(0)
    for b, k, d in ((4, 3, 8), (6, 1, 5), (3, 4, 32)):
        neighbours = rng.normal(size=(b, k, d))
        pred = rng.normal(size=(b, d))
        got = call_without(student_off_manifold_norm, OFF_MANIFOLD, pred, neighbours,
                           what="off_manifold_norm")  # fmt: skip
        got = np.asarray(got, dtype=float)
        assert got.shape == (b,), f"return one norm per prediction, shape ({b},), got {got.shape}"
        if np.allclose(got, np.linalg.norm(pred, axis=1)):
            raise AssertionError("subtract the projection onto the span, not nothing")
        inside = np.einsum("bk,bkd->bd", rng.normal(size=(b, k)), neighbours)
        in_span = call_without(student_off_manifold_norm, OFF_MANIFOLD, inside, neighbours,
                               what="off_manifold_norm")  # fmt: skip
        in_span = np.asarray(in_span, dtype=float)
        assert np.allclose(in_span, 0, atol=1e-6), "a combination of the neighbours has norm 0"
        want = off_manifold_norm(pred, neighbours)
        assert np.allclose(got, want, rtol=1e-6), (
            "least squares: c = argmin ||A c - pred|| with A (D, k) the neighbours as columns"
        )


def check_finite_difference_constant(student_constant) -> None:
    """``student_constant(a_nominal (S, A), a_pert (S, P, A), o_nominal (S, D), o_pert (S, P, D))``
    -> float: per state the largest ``||a_i - a|| / ||o_i - o||`` over perturbations, averaged
    over states."""
    from minipusht.studies.lipschitz import finite_difference_constant

    rng = np.random.default_rng(1)
    s, p, a, d = 5, 7, 2, 6
    args = (
        rng.normal(size=(s, a)),
        rng.normal(size=(s, p, a)),
        rng.normal(size=(s, d)),
        rng.normal(size=(s, p, d)),
    )
    want = finite_difference_constant(*args)
    got = float(call_without(student_constant, FINITE_DIFFERENCE, *args, what="the constant"))
    a_nom, a_pert, o_nom, o_pert = args
    ratio = np.linalg.norm(a_pert - a_nom[:, None], axis=-1) / np.linalg.norm(
        o_pert - o_nom[:, None], axis=-1
    )
    if np.isclose(got, ratio.mean()):
        raise AssertionError("take the max over perturbations per state, then the mean")
    if np.isclose(got, ratio.max()):
        raise AssertionError("the max is per state; then average the states' maxima")
    assert np.isclose(got, want), f"got {got:.4f}, expected {want:.4f}"
    # A linear policy a = M o has constant ||M (o_i - o)|| / ||o_i - o|| <= ||M||_op.
    m = rng.normal(size=(a, d))
    o_nom, o_pert = args[2], args[3]
    linear = (o_nom @ m.T, o_pert @ m.T, o_nom, o_pert)
    lin = float(call_without(student_constant, FINITE_DIFFERENCE, *linear, what="the constant"))
    assert lin <= np.linalg.norm(m, 2) + 1e-9, "a linear map's ratio cannot exceed its norm"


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
