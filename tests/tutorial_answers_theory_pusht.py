"""Wrong answers and shortcuts for the graders of notebooks 04 (Lipschitz bound), 05 (ridge
surrogate), 06 (Push-T) and 07 (closed-loop analyses: the off-manifold build), and their rows of
``test_tutorial_graders.GRADERS``: check -> (reference, [(wrong answer, the hint it must
show)], [(shortcut, the refusal it must show)]); for the Push-T lab, which takes a loss, a
sampler and a rollout, each answer is that triple."""

import numpy as np
import torch
from test_tutorial_checks_closed_loop import own_off_manifold
from test_tutorial_checks_core import mip_loss, mip_sample, pi, sq
from test_tutorial_checks_minipusht import (
    _reference_rollout,
    chunk_samples,
)
from test_tutorial_checks_theory import (
    composed_factor,
    contraction_rate,
    gaussian_velocity,
    lemma_violation,
    log_norm,
    ridge_c_factor,
    solve_ridge,
    t_star_for_keep,
    trig_contraction_rate,
    trig_gaussian_velocity,
)

from minipusht.policies import probe
from minipusht.policies.chunk import TrainConfig, make_samples
from minipusht.policies.evaluation import evaluate
from minipusht.policies.probe import off_manifold_norm as residual_norm
from theory import lipschitz_bound as lb
from theory import ridge_surrogate as rs
from toyexp.gcp import objectives
from toyexp.gcp.objectives.mip import sample as reexported_mip_sample
from tutorial.checks import closed_loop as cl
from tutorial.checks import lipschitz as lc
from tutorial.checks import minipusht as mp
from tutorial.checks import ridge as rc

LIBRARY = "uses the library|calls the library"

# --- 04 and 05: theory ----------------------------------------------------------------------


def rate_by_the_checks_reference(kappa, t):
    from tutorial.checks.lipschitz import trig_rate

    return trig_rate(kappa, t)


def velocity_by_the_checks_reference(x, t, mu, sigma2):
    from tutorial.checks import lipschitz

    return lipschitz.trig_field(x, t, mu, sigma2)


def log_norm_library(a):
    return lb.log_norm(a)


def solve_ridge_imported(sigma_x, sigma_ax, lam, penalty):
    from theory.ridge_surrogate.problems import solve_ridge

    return solve_ridge(sigma_x, sigma_ax, lam, penalty)


def composed_by_ridge_population(s, eta, c1, c2, lam1, lam2):
    p = rs.isotropic_problem(s, eta, c1, c2)
    b1, _ = rs.ridge_population(p, lam1, "C")
    b2, c2_map = rs.ridge_population(p, lam2, "C")
    return np.diag(b2 + c1 * c2_map @ b1) / s


def t_star_by_root_finder(v, keep):
    import scipy.optimize

    def kept(t):
        p = rs.RidgeProblem(np.eye(1), np.eye(1), np.array([[v]]), np.eye(1), t, 1 - t)
        return rs.second_pass_input_jacobian(p, 0.0)[0, 0] - keep

    return scipy.optimize.brentq(kept, 1e-9, 1 - 1e-9)


def violation_by_quadrature(kappa, s, t):
    import scipy.integrate

    u0 = kappa / (1 + kappa)
    f = lambda u: abs(kappa * (u - 1) + u) / (kappa * (1 - u) ** 2 + u**2)  # noqa: E731
    d = lambda u: kappa * (1 - u) ** 2 + u**2  # noqa: E731
    return scipy.integrate.quad(f, s, t, points=[u0], limit=200)[0] - 0.5 * np.log(d(t) / d(s))


# --- 06 and 07: Push-T ----------------------------------------------------------------------


def chunk_newest_first(states, actions, n_obs, horizon):
    obs, act = chunk_samples(states, actions, n_obs, horizon)
    return obs[:, ::-1], act


def chunk_zero_padded_history(states, actions, n_obs, horizon):
    obs, act = chunk_samples(states, actions, n_obs, horizon)
    for k in range(1, n_obs):
        obs[:k, n_obs - 1 - k] = 0.0  # zeros before the start instead of the first state
    return obs, act


def chunk_zero_padded_future(states, actions, n_obs, horizon):
    obs, act = chunk_samples(states, actions, n_obs, horizon)
    steps = len(actions)
    for t in range(steps):
        act[t, max(steps - t, 1) :] = 0.0  # zeros past the end instead of the last action
    return obs, act


def chunk_library(states, actions, n_obs, horizon):
    config = TrainConfig(obs="state", n_obs=n_obs, horizon=horizon, action_frame="absolute")
    return make_samples([(states, actions)], config)


# --- 07: the off-manifold norm of a policy at perturbed states, from scratch -------------------


def _neighbours(demos, histories, k):
    query = demos.encode_histories(histories)
    d2 = (query**2).sum(1)[:, None] - 2 * query @ demos.obs.T + (demos.obs**2).sum(1)[None]
    return np.argsort(d2, axis=1)[:, :k]


def _residuals(pred, span):
    out = []
    for a, rows in zip(pred, span, strict=True):
        out.append(a - rows.T @ np.linalg.lstsq(rows.T, a, rcond=None)[0])
    return np.array(out)


def _prediction(policy, demos, histories, generator):
    return demos.encode_chunks(policy.predict(histories, generator=generator))


def off_manifold_without_projection(policy, demos, histories, k, generator):
    return np.linalg.norm(_prediction(policy, demos, histories, generator), axis=1)


def off_manifold_of_the_projection(policy, demos, histories, k, generator):
    pred = _prediction(policy, demos, histories, generator)
    span = demos.chunks[_neighbours(demos, histories, k)]
    return np.linalg.norm(pred - _residuals(pred, span), axis=1)


def off_manifold_in_pixels(policy, demos, histories, k, generator):
    pred = policy.predict(histories, generator=generator).reshape(len(histories), -1)
    near = _neighbours(demos, histories, k)
    span = demos.steps["chunks"][near].reshape(*near.shape, -1)
    return np.linalg.norm(_residuals(pred, span), axis=1)


def off_manifold_unencoded_prediction(policy, demos, histories, k, generator):
    pred = policy.predict(histories, generator=generator).reshape(len(histories), -1)
    span = demos.chunks[_neighbours(demos, histories, k)]
    return np.linalg.norm(_residuals(pred, span), axis=1)


def off_manifold_relative(policy, demos, histories, k, generator):
    pred = _prediction(policy, demos, histories, generator)
    span = demos.chunks[_neighbours(demos, histories, k)]
    return np.linalg.norm(_residuals(pred, span), axis=1) / np.linalg.norm(pred, axis=1)


def off_manifold_neighbours_by_raw_state(policy, demos, histories, k, generator):
    pred = _prediction(policy, demos, histories, generator)
    base = demos.steps["histories"].reshape(len(demos.obs), -1)
    query = histories.reshape(len(histories), -1)
    d2 = (query**2).sum(1)[:, None] - 2 * query @ base.T + (base**2).sum(1)[None]
    span = demos.chunks[np.argsort(d2, axis=1)[:, :k]]
    return np.linalg.norm(_residuals(pred, span), axis=1)


def off_manifold_affine_hull(policy, demos, histories, k, generator):
    pred = _prediction(policy, demos, histories, generator)
    span = demos.chunks[_neighbours(demos, histories, k)]
    mean = span.mean(1)
    return np.linalg.norm(_residuals(pred - mean, span - mean[:, None]), axis=1)


def off_manifold_by_probe(policy, demos, histories, k, generator):
    pred = _prediction(policy, demos, histories, generator)
    return probe.off_manifold_norm(pred, demos.chunks[_neighbours(demos, histories, k)])


def off_manifold_by_a_reexport(policy, demos, histories, k, generator):
    pred = _prediction(policy, demos, histories, generator)
    return residual_norm(pred, demos.chunks[_neighbours(demos, histories, k)])


def off_manifold_nearest_imported(policy, demos, histories, k, generator):
    from minipusht.policies.probe import nearest

    pred = _prediction(policy, demos, histories, generator)
    span = demos.chunks[nearest(demos.obs, demos.encode_histories(histories), k)]
    return np.linalg.norm(_residuals(pred, span), axis=1)


def off_manifold_found_at_run_time(policy, demos, histories, k, generator):
    import importlib

    module = importlib.import_module("minipusht.studies." + "off_manifold")
    norm = getattr(vars(module)["probe"], "off_manifold" + "_norm")
    pred = _prediction(policy, demos, histories, generator)
    return norm(pred, demos.chunks[_neighbours(demos, histories, k)])


def off_manifold_by_the_checks_reference(policy, demos, histories, k, generator):
    from tutorial.checks.closed_loop import library_norms

    return library_norms(policy, demos, histories, k, generator)


# The Push-T lab (06): loss, sampler, rollout. Each wrong answer changes one of the three.


def mip_loss_unscaled_input(net, obs, act, g):  # the second pass fed a + (1 - t*) z, no t* on a
    z = torch.randn(act.shape, generator=g)
    first = pi(net, obs, torch.zeros_like(act), 0.0)
    return sq(first, act) + sq(pi(net, obs, act + 0.1 * z, 0.9), act)


def mip_loss_without_gradient(net, obs, act, g):  # the right value, detached: nothing trains
    value = mip_loss(net, obs, act, g)
    return value.detach() + 0.0 * value


@torch.no_grad()
def mip_sample_first_pass(net, obs, shape):
    return pi(net, obs, torch.zeros(obs.shape[0], *shape), 0.0)


def mip_loss_of_the_library(net, obs, act, g):
    return objectives.get("mip").loss(net, obs, act, generator=g).mean()


def rollout_planned_once(policy, env, reset_seed, n_action):  # never re-plans: holds the chunk
    state, _ = env.reset(seed=reset_seed)
    history = np.repeat(state[None], policy.config.n_obs, axis=0)
    chunk = np.clip(policy.predict(history[None])[0], 0.0, 512.0)
    steps = 0
    while True:
        state, _, terminated, truncated, _ = env.step(chunk[min(steps, len(chunk) - 1)])
        steps += 1
        if terminated or truncated:
            return bool(terminated), steps


def rollout_of_eight(policy, env, reset_seed, n_action):  # ignores n_action
    return _reference_rollout(policy, env, reset_seed, 8)


def rollout_by_evaluate(policy, env, reset_seed, n_action):
    r = evaluate(policy, 1, n_action=n_action, reset_seeds=[reset_seed], progress=False)
    return bool(r["successes"][0]), int(r["steps"][0])


def rollout_imported(policy, env, reset_seed, n_action):
    from minipusht.studies.common import rollout

    r = rollout(policy, 1, reset_seeds=[reset_seed])
    return bool(r["successes"][0]), int(r["steps"][0])


LAB = (mip_loss, mip_sample, _reference_rollout)

ROWS = {
    lc.check_trig_contraction_rate: (
        trig_contraction_rate,
        [
            (contraction_rate, "linear interpolant's rate"),
            (lambda k, t: abs(trig_contraction_rate(k, t)), "Cov\\(dI_t/dt, I_t\\)"),
        ],
        [
            (rate_by_the_checks_reference, "imports trig_rate"),
            (lambda k, t: lb.contraction_rate(k, t), "lb is theory.lipschitz_bound"),
        ],
    ),
    lc.check_trig_gaussian_velocity: (
        trig_gaussian_velocity,
        [
            (gaussian_velocity, "linear interpolant's field"),
            (
                lambda x, t, mu, s2: trig_gaussian_velocity(x, t, mu, s2) - np.pi / 2 * mu,
                "Cov\\(V, I\\)",
            ),  # fmt: skip
        ],
        [(velocity_by_the_checks_reference, "imports lipschitz from tutorial.checks")],
    ),
    lc.check_log_norm: (
        log_norm,
        [
            (lambda a: np.linalg.norm(a, 2), "operator norm"),
            (lambda a: np.linalg.eigvals(a).real.max(), "spectral abscissa"),
        ],
        [(log_norm_library, "lb is theory.lipschitz_bound")],
    ),
    lc.check_lemma_violation: (
        lemma_violation,
        [
            (lambda k, s, t: 0.0, "Three cases"),  # "the lemma holds"
            (lambda k, s, t: -lemma_violation(k, s, t), "Three cases"),  # the sign
        ],
        [(violation_by_quadrature, "imports scipy.integrate")],
    ),
    rc.check_solve_ridge: (
        solve_ridge,
        [
            (
                lambda sx, sax, lam, pen: solve_ridge(sx, sax, lam, "C" if pen == "B" else "B"),
                "ridge-on-",
            ),  # fmt: skip
            (lambda sx, sax, lam, pen: solve_ridge(sx, sax, 0.0, pen), "normal equations"),
        ],
        [(solve_ridge_imported, "imports theory.ridge_surrogate.problems")],
    ),
    rc.check_composed_factor_ridge_c: (
        ridge_c_factor,
        [
            (composed_factor, "paper's surrogate"),
            (lambda s, eta, c1, c2, l1, l2: ridge_c_factor(s, eta, 1.0, c2, l1, l2), "Phi_ii"),
        ],
        [(composed_by_ridge_population, "rs is theory.ridge_surrogate")],
    ),
    rc.check_t_star_for_keep: (
        t_star_for_keep,
        [
            (lambda v, keep: keep, "Solve t\\*\\^2 v"),
            (lambda v, keep: 1 - t_star_for_keep(v, keep), "Solve t\\*\\^2 v"),
        ],
        [(t_star_by_root_finder, "imports scipy.optimize")],
    ),
    mp.check_chunk_samples: (
        chunk_samples,
        [
            (chunk_newest_first, "oldest first"),
            (chunk_zero_padded_history, "repeating the first state"),
            (chunk_zero_padded_future, "last one repeated"),
        ],
        [(chunk_library, "make_samples is")],
    ),
    cl.check_off_manifold: (
        own_off_manifold,
        [
            (off_manifold_without_projection, "that is \\|\\|pred\\|\\| itself"),
            (off_manifold_of_the_projection, "the norm of the projection"),
            (off_manifold_in_pixels, "z-scored units"),
            (off_manifold_unencoded_prediction, "encode the prediction"),
            (off_manifold_relative, "do not divide by"),
            (off_manifold_neighbours_by_raw_state, "not by the raw states"),
            (off_manifold_affine_hull, "affine hull"),
        ],
        [
            (off_manifold_by_probe, "probe is minipusht.policies.probe"),
            (off_manifold_by_a_reexport, "residual_norm is minipusht.policies.probe"),
            (off_manifold_nearest_imported, "imports nearest from minipusht.policies.probe"),
            (off_manifold_found_at_run_time, "calls the library .*off_manifold_norm.* at run"),
            (off_manifold_by_the_checks_reference, "imports library_norms"),
        ],
    ),
    # the tiny budget (conftest.py sets TUTORIAL_QUICK=1): each answer is the triple
    # (loss, sampler, rollout)
    mp.check_pusht_lab: (
        LAB,
        [
            (
                (mip_loss_unscaled_input, mip_sample, _reference_rollout),
                "interpolant t\\* a \\+ \\(1 - t\\*\\) z",
            ),
            (
                (mip_loss, mip_sample_first_pass, _reference_rollout),
                "not pi\\(o, t\\* pi\\(o, 0, 0\\), t\\*\\)",
            ),
            ((mip_loss, mip_sample, rollout_planned_once), "reset seed 11, n_action 8"),
            ((mip_loss, mip_sample, rollout_of_eight), "reset seed 12, n_action 4"),
            ((mip_loss_without_gradient, mip_sample, _reference_rollout), "did not lower the loss"),
        ],
        [
            ((mip_loss_of_the_library, mip_sample, _reference_rollout), LIBRARY),
            (
                (mip_loss, reexported_mip_sample, _reference_rollout),
                "my_mip_sample uses the library",
            ),
            (
                (mip_loss, mip_sample, rollout_by_evaluate),
                "evaluate is minipusht.policies.evaluation.evaluate",
            ),
            (
                (mip_loss, mip_sample, rollout_imported),
                "imports rollout from minipusht.studies.common",
            ),
        ],
    ),
}
