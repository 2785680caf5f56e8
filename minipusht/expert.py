"""A scripted Push-T expert: greedy quasi-static pushing with collision-free approaches.

Why it works. With ``space.damping = 0`` the block keeps no velocity between substeps, so it
moves only while the agent pushes it, and the contacts are frictionless (see ``env.py``). A
frictionless point push at contact point ``c`` with inward direction ``f`` then moves the block
by the inelastic-impulse twist (per unit of agent motion along ``f``)

    v = J f,  omega = J m / I,  m = (c - cog) x f,  J = 1 / (1/M + m^2 / I),

which the expert uses as a local model of the block's response. Every step it scores every
candidate contact (points along the T's outline and directions in the cone of each convex
corner) by how well its twist points along the pose error, in the metric
``V = |e_cog|^2 + L^2 e_angle^2``: a twist ``w`` at the error ``e`` can lower ``V`` by
``<e, w>^2 / |w|^2`` at best, a fraction ``cos^2`` of it. If the agent is at a contact whose
push is still well aligned it pushes there, with a lead proportional to the locally optimal
distance ``<e, w> / |w|^2`` (between a floor and a cap); otherwise it heads for the
well-aligned candidate with the shortest collision-free approach (a visibility graph around
the T inflated by the agent's radius, followed by pure pursuit). Everything is recomputed
from the true state, so the loop corrects the model's errors. Its targets are finally
blended with its previous target (``smoothing``), like a hand that cannot jump: this makes the
demonstrations much easier to fit (measured: see ``minipusht/results/README.md``).

Styles: "deterministic" (ties broken by a fixed order); "multimodal" (chooses at random among
near-equally good contacts and approach paths, e.g. which side of the T to go around);
"noisy" (Gaussian noise on every action); "delayed" (random pauses, holding position).
The geometry it plans with (distances to the T, candidate contacts, waypoints, pursuit) is in
``expert_geometry.py``.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from minipusht import expert_geometry as geometry
from minipusht.env import (
    AGENT_RADIUS,
    BLOCK_MASS,
    BOX_RECTS,
    GOAL_POSE,
    WORKSPACE,
    block_center_of_gravity,
    block_moment,
)

STYLES = ("deterministic", "multimodal", "noisy", "delayed")


@dataclass(frozen=True)
class ExpertConfig:
    """Tuning of the expert (pixels, radians, control steps)."""

    angle_scale: float = 60.0  # L in V = |e_cog|^2 + L^2 e_angle^2
    clearance: float = 5.0  # extra distance kept from the block while travelling
    standoff: float = 8.0  # where the approach ends, in front of the contact
    select_ratio: float = 0.7  # candidates within this fraction of the best cos^2 are eligible
    keep_ratio: float = 0.3  # keep pushing while cos^2 >= keep_ratio * best cos^2 ...
    keep_cos2: float = 0.2  # ... and >= this
    stop_push: float = 0.3  # ... and its optimal push length (pixels) is at least this
    line_tol: float = 4.0  # the agent is "on" a contact's approach line within this distance
    lead_floor: float = 6.0  # pixels: the push target stays at least this far ahead ...
    lead_err: float = 0.5  # ... or this fraction of sqrt(V) when the error is small
    min_cos2: float = 0.15  # never push with a worse alignment than this
    max_push: float = 12.0  # pixels of block motion asked for per control step
    lead: float = 2.0  # target = contact + lead * push (the PD controller lags its target)
    travel_step: float = 40.0  # carrot distance along the approach path
    waypoint_tol: float = 8.0
    edge_spacing: float = 4.0  # spacing of candidate contacts along the outline
    path_ratio: float = 1.3  # multimodal: paths up to this factor of the shortest are eligible
    smoothing: float = 0.5  # blend of the previous action into the new one (a hand's lag)
    noise_std: float = 4.0  # noisy: action noise in pixels
    pause_prob: float = 0.04  # delayed: probability per step of starting a pause
    pause_max: int = 6  # delayed: a pause lasts 1..pause_max steps


class Expert:
    """Scripted Push-T expert. ``act(env)`` reads the true state from ``env.unwrapped``.

    Apart from the smoothing (which remembers the previous target) the deterministic style
    is a function of the current state, with no plan carried between steps:

    - push: if the agent is at a candidate contact, or on its approach line, and that push is
      still well aligned (``cos^2 >= keep``), push there;
    - travel: otherwise pick, among the well-aligned candidates (``cos^2 >= select_ratio`` x the
      best), the one with the shortest collision-free approach, and follow that path; from a
      contact it slides off sideways rather than backing away against its last push.

    Pushing continues down to a lower alignment than the one needed to start a push, so the
    agent's position relative to the block provides the hysteresis that keeps pushes long.
    The multimodal style draws its route among near-equal ones when a journey starts and keeps
    it until the push begins.

    Args:
        style: one of ``STYLES``.
        seed: seeds the expert's own ``numpy.random.Generator`` (random choices, noise, pauses).
        config: tuning, see ``ExpertConfig``.
    """

    def __init__(
        self, style: str = "deterministic", seed: int = 0, config: ExpertConfig | None = None
    ):
        if style not in STYLES:
            raise ValueError(f"style must be one of {STYLES}, got {style!r}")
        self.style = style
        self.cfg = config or ExpertConfig()
        self.seed = seed
        self.rng = np.random.default_rng(seed)
        self.contact, self.force, self.agent_at, self.standoff = geometry.candidates(self.cfg)
        cog = np.array(block_center_of_gravity())
        self.cog = cog
        inertia = block_moment()
        r = self.contact - cog
        m = r[:, 0] * self.force[:, 1] - r[:, 1] * self.force[:, 0]
        jn = 1.0 / (1.0 / BLOCK_MASS + m * m / inertia)
        self.twist_v = jn[:, None] * self.force  # block-frame translation per unit push
        self.twist_w = jn * m / inertia  # rotation per unit push
        lam = self.cfg.angle_scale**2
        self.twist_norm2 = (self.twist_v**2).sum(1) + lam * self.twist_w**2
        self.nodes = geometry.graph_nodes(self.cfg)
        # Visibility in the block frame does not depend on the pose: compute it once.
        radius = AGENT_RADIUS + self.cfg.clearance
        n = len(self.nodes)
        self.node_edges = np.full((n, n), np.inf)
        for i in range(n):
            for j in range(n):
                if i != j and geometry.seg_clear(self.nodes[i], self.nodes[j], radius):
                    self.node_edges[i, j] = float(np.hypot(*(self.nodes[i] - self.nodes[j])))
        self.node_to_standoff = np.full((n, len(self.standoff)), np.inf)
        for i in range(n):
            for k, point in enumerate(self.standoff):
                if geometry.seg_clear(self.nodes[i], point, radius):
                    self.node_to_standoff[i, k] = float(np.hypot(*(self.nodes[i] - point)))
        self.reset()

    def reset(self, seed: int | None = None) -> None:
        """Forget the multimodal route choice and pauses (call at episode start); reseed."""
        if seed is not None:
            self.seed = seed
            self.rng = np.random.default_rng(seed)
        self.target_k: int | None = None  # the candidate being approached or pushed
        self.pushing = False
        self.path: list[np.ndarray] = []
        self.route: tuple[int, list[np.ndarray]] | None = None  # multimodal: committed route
        self.pause_left = 0
        self.intended: np.ndarray | None = None  # last action before the noisy style's noise

    # ------------------------------------------------------------------------------ scoring
    def _errors(self, pose) -> tuple[float, float, float]:
        """Pose error: (e_x, e_y) of the centre of gravity in the block frame, angle error."""
        x, y, a = pose
        c, s = math.cos(a), math.sin(a)
        gx, gy, ga = GOAL_POSE
        cg, sg = math.cos(ga), math.sin(ga)
        cogx, cogy = self.cog
        ex = (gx + cg * cogx - sg * cogy) - (x + c * cogx - s * cogy)
        ey = (gy + sg * cogx + cg * cogy) - (y + s * cogx + c * cogy)
        return c * ex + s * ey, -s * ex + c * ey, geometry.wrap(ga - a)

    def _alignment(self, pose) -> tuple[np.ndarray, np.ndarray, float]:
        """cos^2 of each candidate's twist with the error, its optimal push length, sqrt(V)."""
        exl, eyl, ea = self._errors(pose)
        lam = self.cfg.angle_scale**2
        v_err = exl * exl + eyl * eyl + lam * ea * ea
        score = self.twist_v[:, 0] * exl + self.twist_v[:, 1] * eyl + lam * self.twist_w * ea
        cos2 = np.where(score > 0, score**2 / (self.twist_norm2 * max(v_err, 1e-12)), 0.0)
        return cos2, score / self.twist_norm2, math.sqrt(v_err)

    def _feasible(self, pose) -> np.ndarray:
        """Candidates whose agent contact and standoff positions lie inside the action box."""
        pts = np.concatenate([self.agent_at, self.standoff])
        w = geometry.to_world(pose, pts)
        ok = np.all((w >= 1.0) & (w <= WORKSPACE - 1.0), axis=1)
        return ok[: len(self.agent_at)] & ok[len(self.agent_at) :]

    # ------------------------------------------------------------------------------ planning
    def _routes(self, pose, start: np.ndarray, targets: np.ndarray) -> tuple[np.ndarray, list]:
        """Shortest collision-free path lengths from ``start`` to the standoffs ``targets``.

        Returns (lengths (len(targets),), a function giving the waypoints to target index i).
        Dijkstra over the corner graph (block frame), with the start's visibility checked now.
        """
        radius = AGENT_RADIUS + self.cfg.clearance
        # From a start inside the clearance band (e.g. at a contact), allow first legs that
        # come no closer to the T than the start already is: the agent slides off sideways
        # instead of backing away against the direction it was pushing in.
        start_radius = min(radius, geometry.dist_to_t(*start) - 1.0)
        world = geometry.to_world(pose, self.nodes)
        node_ok = np.all((world >= 0.0) & (world <= WORKSPACE), axis=1)
        n = len(self.nodes)
        dist = np.full(n, np.inf)
        prev = np.full(n, -1)
        for i in range(n):
            if node_ok[i] and geometry.seg_clear(start, self.nodes[i], start_radius):
                dist[i] = float(np.hypot(*(self.nodes[i] - start)))
        done = np.zeros(n, dtype=bool)
        for _ in range(n):
            open_ = np.where(done | ~node_ok, np.inf, dist)
            i = int(np.argmin(open_))
            if not np.isfinite(open_[i]):
                break
            done[i] = True
            relax = dist[i] + self.node_edges[i]
            better = node_ok & ~done & (relax < dist)
            dist[better] = relax[better]
            prev[better] = i
        via = dist[:, None] + self.node_to_standoff[:, targets]  # (nodes, targets)
        best_node = np.argmin(via, axis=0)
        lengths = via[best_node, np.arange(len(targets))]
        direct = np.array(
            [geometry.seg_clear(start, self.standoff[k], start_radius) for k in targets], dtype=bool
        )
        direct_len = np.hypot(*(self.standoff[targets] - start).T)
        use_direct = direct & (direct_len <= lengths)
        lengths = np.where(use_direct, direct_len, lengths)

        def waypoints(i: int) -> list[np.ndarray]:
            if use_direct[i]:
                return [self.standoff[targets[i]]]
            chain, node = [], int(best_node[i])
            while node >= 0:
                chain.append(self.nodes[node])
                node = int(prev[node])
            return chain[::-1] + [self.standoff[targets[i]]]

        return lengths, waypoints

    def _escape(self, agent_l: np.ndarray) -> np.ndarray:
        """A point just outside the inflated T, straight away from the nearest part of the T."""
        radius = AGENT_RADIUS + self.cfg.clearance + 1.0
        d = geometry.dist_to_t(*agent_l)
        if d >= radius:
            return agent_l
        best_r, best_q = None, None
        for r in BOX_RECTS:
            qx = min(max(agent_l[0], r[0]), r[1])
            qy = min(max(agent_l[1], r[2]), r[3])
            dd = math.hypot(agent_l[0] - qx, agent_l[1] - qy)
            if best_r is None or dd < best_r:
                best_r, best_q = dd, (qx, qy)
        direction = agent_l - np.array(best_q)
        norm = float(np.hypot(*direction))
        if norm < 1e-6:  # centre inside the T: leave away from the centre of gravity
            direction = agent_l - self.cog
            norm = float(np.hypot(*direction)) or 1.0
        return agent_l + direction / norm * (radius - d + 1.0)

    # ------------------------------------------------------------------------------ acting
    def act(self, env) -> np.ndarray:
        """Target position (2,) for the agent, clipped to the action box."""
        base = env.unwrapped
        bx, by = base.block.position
        pose = (bx, by, base.block.angle)
        agent = np.array(base.agent.position)
        if self.style == "delayed":
            if self.pause_left == 0 and self.rng.random() < self.cfg.pause_prob:
                self.pause_left = int(self.rng.integers(1, self.cfg.pause_max + 1))
            if self.pause_left > 0:
                self.pause_left -= 1
                self.intended = np.clip(agent, 0.0, WORKSPACE)
                return self.intended
        action = np.clip(self._act(pose, agent), 0.0, WORKSPACE)
        if self.cfg.smoothing > 0 and self.intended is not None:
            action = (1 - self.cfg.smoothing) * action + self.cfg.smoothing * self.intended
        self.intended = action
        if self.style == "noisy":
            action = np.clip(
                action + self.rng.normal(0.0, self.cfg.noise_std, size=2), 0, WORKSPACE
            )
        return action

    def _act(self, pose, agent: np.ndarray) -> np.ndarray:
        cfg = self.cfg
        agent_l = geometry.to_local(pose, agent[None])[0]
        cos2, push_len, err = self._alignment(pose)
        feasible = self._feasible(pose)
        best = float(cos2[feasible].max()) if feasible.any() else 0.0
        # Push: the agent is at a contact (or on its approach line) that is still aligned.
        on_line = geometry.seg_dist_many(agent_l, self.standoff, self.agent_at) < cfg.line_tol
        keep = max(cfg.keep_cos2, cfg.keep_ratio * best)
        pushable = on_line & feasible & (cos2 >= keep) & (push_len >= cfg.stop_push)
        if pushable.any():
            k = int(np.flatnonzero(pushable)[np.argmax(cos2[pushable])])
            self.target_k, self.pushing, self.route = k, True, None
            floor = min(cfg.lead_floor, cfg.lead_err * err)
            lead = min(max(cfg.lead * float(push_len[k]), floor), cfg.lead * cfg.max_push)
            return geometry.to_world(pose, (self.agent_at[k] + self.force[k] * lead)[None])[0]
        # Travel towards the best reachable well-aligned contact.
        self.pushing = False
        if self.route is not None and self.style == "multimodal":
            k, path = self.route
        else:
            eligible = np.flatnonzero(
                feasible & (cos2 >= max(cfg.select_ratio * best, cfg.min_cos2))
            )
            if len(eligible) == 0:
                eligible = np.flatnonzero(feasible & (cos2 > 0))
            if len(eligible) == 0:  # nothing to do from here: back off from the block
                self.target_k = None
                return geometry.to_world(pose, self._escape(agent_l)[None])[0]
            overlapping = geometry.dist_to_t(*agent_l) < AGENT_RADIUS - 1.0
            start = self._escape(agent_l) if overlapping else agent_l
            lengths, waypoints = self._routes(pose, start, eligible)
            lengths = lengths + float(np.hypot(*(start - agent_l)))
            if not np.isfinite(lengths).any():
                self.target_k = None
                return geometry.to_world(pose, start[None])[0]
            shortest = float(lengths.min())
            if self.style == "multimodal":
                pool = np.flatnonzero(lengths <= cfg.path_ratio * shortest + 20.0)
                i = int(pool[self.rng.integers(len(pool))])
            else:
                # Shortest approach; among near-ties the best aligned, then the lowest index.
                pool = np.flatnonzero(lengths <= shortest + 10.0)
                i = int(pool[np.lexsort((pool, -lengths[pool], -cos2[eligible[pool]]))[0]])
            k = int(eligible[i])
            path = ([start] if start is not agent_l else []) + waypoints(i)
            if self.style == "multimodal":
                self.route = (k, path)
        self.target_k = k
        while path and (
            np.hypot(*(path[0] - agent_l)) < cfg.waypoint_tol
            or (len(path) > 1 and geometry.passed(agent_l, path[0], path[1], cfg.waypoint_tol))
        ):
            path.pop(0)
        self.path = path
        if not path:  # at the standoff: go in along the approach line
            self.route = None
            return geometry.to_world(pose, self.agent_at[k][None])[0]
        return geometry.to_world(pose, geometry.pursuit(agent_l, path, cfg.travel_step)[None])[0]


def run_episode(env, expert: Expert, seed: int, max_steps: int | None = None) -> dict:
    """Roll the expert out from ``env.reset(seed=seed)``.

    Returns dict with ``obs`` (T+1, obs_dim), ``actions`` (T, 2) as executed, ``intended``
    (T, 2) the expert's actions before the noisy style's noise, ``coverage`` (T,), ``success``
    (bool), ``steps`` (int). Stops at success or the env's time limit.
    """
    obs, _ = env.reset(seed=seed)
    expert.reset()
    observations, actions, intended, coverages = [obs], [], [], []
    success = False
    t = 0
    while True:
        action = expert.act(env)
        obs, _, terminated, truncated, info = env.step(action)
        observations.append(obs)
        actions.append(action)
        intended.append(expert.intended)
        coverages.append(info["coverage"])
        t += 1
        if terminated or truncated or (max_steps is not None and t >= max_steps):
            success = bool(info["is_success"])
            break
    return {
        "obs": np.array(observations),
        "actions": np.array(actions),
        "intended": np.array(intended),
        "coverage": np.array(coverages),
        "success": success,
        "steps": t,
    }
