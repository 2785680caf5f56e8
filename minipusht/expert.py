"""A scripted Push-T expert: greedy quasi-static pushing with collision-free approaches.

Why it works. With ``space.damping = 0`` the block keeps no velocity between substeps, so it
moves only while the agent pushes it, and the contacts are frictionless (see ``env.py``). A
frictionless point push at contact point ``c`` with inward direction ``f`` then moves the block
by the inelastic-impulse twist (per unit of agent motion along ``f``)

    v = J f,  omega = J m / I,  m = (c - cog) x f,  J = 1 / (1/M + m^2 / I),

which the expert uses as a local model of the block's response. Each decision scores every
candidate contact (points along the T's outline and directions in the cone of each convex
corner) by how well its twist points along the pose error, in the metric
``V = |e_cog|^2 + L^2 e_angle^2``: a twist ``w`` at the error ``e`` can lower ``V`` by
``<e, w>^2 / |w|^2`` at best, a fraction ``cos^2`` of it. Among the well-aligned candidates it
picks the one with the shortest collision-free approach path (a visibility graph around the T
inflated by the agent's radius), walks there, then pushes by the locally optimal distance
``<e, w> / |w|^2`` (capped), re-scoring every step and switching contact only when the current
one has become clearly worse than the best. Everything is recomputed from the true state, so
the loop corrects the model's errors.

Styles: "deterministic" (ties broken by a fixed order); "multimodal" (chooses at random among
near-equally good contacts and approach paths, e.g. which side of the T to go around);
"noisy" (Gaussian noise on every action); "delayed" (random pauses, holding position).
"""

from __future__ import annotations

import heapq
import math
from dataclasses import dataclass

import numpy as np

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
    keep_ratio: float = 0.45  # keep pushing while cos^2 >= keep_ratio * best cos^2
    min_cos2: float = 0.15  # never push with a worse alignment than this
    max_push: float = 8.0  # pixels of block motion asked for per control step
    lead: float = 2.0  # target = contact + lead * push (the PD controller lags its target)
    travel_step: float = 70.0  # carrot distance along the approach path
    waypoint_tol: float = 8.0
    edge_spacing: float = 4.0  # spacing of candidate contacts along the outline
    path_ratio: float = 1.3  # multimodal: paths up to this factor of the shortest are eligible
    noise_std: float = 4.0  # noisy: action noise in pixels
    pause_prob: float = 0.04  # delayed: probability per step of starting a pause
    pause_max: int = 6  # delayed: a pause lasts 1..pause_max steps


def _wrap(angle: float) -> float:
    return (angle + math.pi) % (2 * math.pi) - math.pi


def _point_rect_dist(x: float, y: float, rect) -> float:
    x0, x1, y0, y1 = rect
    dx = max(x0 - x, 0.0, x - x1)
    dy = max(y0 - y, 0.0, y - y1)
    return math.hypot(dx, dy)


def _point_seg_dist(px, py, ax, ay, bx, by) -> float:
    ux, uy = bx - ax, by - ay
    den = ux * ux + uy * uy
    t = 0.0 if den == 0.0 else min(max(((px - ax) * ux + (py - ay) * uy) / den, 0.0), 1.0)
    return math.hypot(px - ax - t * ux, py - ay - t * uy)


def _seg_hits_rect(ax, ay, bx, by, rect) -> bool:
    """Liang-Barsky: does the segment a-b meet the closed rectangle?"""
    x0, x1, y0, y1 = rect
    t0, t1 = 0.0, 1.0
    dx, dy = bx - ax, by - ay
    for p, q in ((-dx, ax - x0), (dx, x1 - ax), (-dy, ay - y0), (dy, y1 - ay)):
        if p == 0.0:
            if q < 0.0:
                return False
        else:
            t = q / p
            if p < 0.0:
                t0 = max(t0, t)
            else:
                t1 = min(t1, t)
            if t0 > t1:
                return False
    return True


def _seg_rect_dist(ax, ay, bx, by, rect) -> float:
    if _seg_hits_rect(ax, ay, bx, by, rect):
        return 0.0
    x0, x1, y0, y1 = rect
    d = min(_point_rect_dist(ax, ay, rect), _point_rect_dist(bx, by, rect))
    for cx, cy in ((x0, y0), (x0, y1), (x1, y0), (x1, y1)):
        d = min(d, _point_seg_dist(cx, cy, ax, ay, bx, by))
    return d


def _seg_clear(a, b, radius: float) -> bool:
    """True if segment a-b (block frame) stays at least ``radius`` from the T."""
    return all(_seg_rect_dist(a[0], a[1], b[0], b[1], r) >= radius for r in BOX_RECTS)


def _dist_to_t(x: float, y: float) -> float:
    return min(_point_rect_dist(x, y, r) for r in BOX_RECTS)


def _candidates(cfg: ExpertConfig):
    """Candidate pushes in the block frame.

    Returns (contact (K, 2), inward direction f (K, 2), agent centre at contact (K, 2),
    standoff point (K, 2)). Contacts near the two concave corners are left out where the
    agent (plus the travel clearance) would not fit.
    """
    ra = AGENT_RADIUS
    keep = ra + cfg.clearance + 1.0  # standoff must be outside the inflated T
    edges = []  # (x0, y0, x1, y1, outward normal)
    edges.append((-60.0, 0.0, 60.0, 0.0, (0.0, -1.0)))  # bar bottom
    edges.append((-60.0, 0.0, -60.0, 30.0, (-1.0, 0.0)))  # bar left
    edges.append((60.0, 0.0, 60.0, 30.0, (1.0, 0.0)))  # bar right
    edges.append((-60.0, 30.0, -15.0 - keep, 30.0, (0.0, 1.0)))  # bar top, left of the stem
    edges.append((15.0 + keep, 30.0, 60.0, 30.0, (0.0, 1.0)))  # bar top, right of the stem
    edges.append((-15.0, 30.0 + keep, -15.0, 120.0, (-1.0, 0.0)))  # stem left
    edges.append((15.0, 30.0 + keep, 15.0, 120.0, (1.0, 0.0)))  # stem right
    edges.append((-15.0, 120.0, 15.0, 120.0, (0.0, 1.0)))  # stem bottom
    contacts, normals = [], []
    for x0, y0, x1, y1, n in edges:
        length = math.hypot(x1 - x0, y1 - y0)
        k = max(int(length // cfg.edge_spacing), 1)
        for i in range(k + 1):
            t = i / k
            contacts.append((x0 + t * (x1 - x0), y0 + t * (y1 - y0)))
            normals.append(n)
    corners = (  # convex corners and their two outward normals
        ((-60.0, 0.0), (-1.0, 0.0), (0.0, -1.0)),
        ((60.0, 0.0), (1.0, 0.0), (0.0, -1.0)),
        ((-60.0, 30.0), (-1.0, 0.0), (0.0, 1.0)),
        ((60.0, 30.0), (1.0, 0.0), (0.0, 1.0)),
        ((-15.0, 120.0), (-1.0, 0.0), (0.0, 1.0)),
        ((15.0, 120.0), (1.0, 0.0), (0.0, 1.0)),
    )
    for c, n1, n2 in corners:
        for w in (0.25, 0.5, 0.75):
            a = w * math.pi / 2
            ca, sa = math.cos(a), math.sin(a)
            contacts.append(c)
            normals.append((ca * n1[0] + sa * n2[0], ca * n1[1] + sa * n2[1]))
    contact = np.array(contacts)
    normal = np.array(normals)
    agent = contact + ra * normal
    standoff = agent + cfg.standoff * normal
    return contact, -normal, agent, standoff


def _graph_nodes(cfg: ExpertConfig) -> np.ndarray:
    """Waypoints around the T (block frame): offsets of its corners, outside the inflated T."""
    d = AGENT_RADIUS + cfg.clearance + 1.5
    return np.array(
        [
            (-60.0 - d, -d),
            (60.0 + d, -d),
            (60.0 + d, 30.0 + d),
            (15.0 + d, 30.0 + d),
            (15.0 + d, 120.0 + d),
            (-15.0 - d, 120.0 + d),
            (-15.0 - d, 30.0 + d),
            (-60.0 - d, 30.0 + d),
        ]
    )


class Expert:
    """Scripted Push-T expert. ``act(env)`` reads the true state from ``env.unwrapped``.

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
        self.contact, self.force, self.agent_at, self.standoff = _candidates(self.cfg)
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
        self.nodes = _graph_nodes(self.cfg)
        self.reset()

    def reset(self, seed: int | None = None) -> None:
        """Forget the current plan (call at every episode start); optionally reseed."""
        if seed is not None:
            self.seed = seed
            self.rng = np.random.default_rng(seed)
        self.target_k: int | None = None
        self.path: list[np.ndarray] = []  # remaining waypoints (block frame)
        self.pushing = False
        self.pause_left = 0

    # ------------------------------------------------------------------------------ scoring
    def _alignment(self, pose) -> tuple[np.ndarray, np.ndarray]:
        """cos^2 between each candidate's twist and the pose error, and its optimal push length."""
        x, y, a = pose
        c, s = math.cos(a), math.sin(a)
        gx, gy, ga = GOAL_POSE
        cg, sg = math.cos(ga), math.sin(ga)
        cogx, cogy = self.cog
        ex = (gx + cg * cogx - sg * cogy) - (x + c * cogx - s * cogy)
        ey = (gy + sg * cogx + cg * cogy) - (y + s * cogx + c * cogy)
        ea = _wrap(ga - a)
        exl, eyl = c * ex + s * ey, -s * ex + c * ey  # error in the block frame
        lam = self.cfg.angle_scale**2
        v_err = ex * ex + ey * ey + lam * ea * ea
        score = self.twist_v[:, 0] * exl + self.twist_v[:, 1] * eyl + lam * self.twist_w * ea
        cos2 = np.where(score > 0, score**2 / (self.twist_norm2 * max(v_err, 1e-12)), 0.0)
        return cos2, score / self.twist_norm2

    def _feasible(self, pose) -> np.ndarray:
        """Candidates whose agent contact and standoff positions lie inside the action box."""
        pts = np.concatenate([self.agent_at, self.standoff])
        w = _to_world(pose, pts)
        ok = np.all((w >= 1.0) & (w <= WORKSPACE - 1.0), axis=1)
        return ok[: len(self.agent_at)] & ok[len(self.agent_at) :]

    # ------------------------------------------------------------------------------ planning
    def _plan(self, start: np.ndarray, goal: np.ndarray, pose) -> tuple[float, list[np.ndarray]]:
        """Shortest collision-free path (block frame) from start to goal; (inf, []) if none."""
        radius = AGENT_RADIUS + self.cfg.clearance
        node_ok = np.all(
            (_to_world(pose, self.nodes) >= 0.0) & (_to_world(pose, self.nodes) <= WORKSPACE), 1
        )
        pts = [start] + [n for n, ok in zip(self.nodes, node_ok, strict=True) if ok] + [goal]
        n = len(pts)
        goal_i = n - 1
        best = [math.inf] * n
        prev = [-1] * n
        best[0] = 0.0
        heap = [(0.0, 0)]
        done = [False] * n
        while heap:
            d, i = heapq.heappop(heap)
            if done[i]:
                continue
            done[i] = True
            if i == goal_i:
                break
            for j in range(1, n):
                if done[j]:
                    continue
                if not _seg_clear(pts[i], pts[j], radius):
                    continue
                nd = d + float(math.hypot(*(pts[j] - pts[i])))
                if nd < best[j]:
                    best[j], prev[j] = nd, i
                    heapq.heappush(heap, (nd, j))
        if not math.isfinite(best[goal_i]):
            return math.inf, []
        path, i = [], goal_i
        while i > 0:
            path.append(pts[i])
            i = prev[i]
        return best[goal_i], path[::-1]

    def _escape(self, agent_l: np.ndarray) -> np.ndarray:
        """A point just outside the inflated T, straight away from the nearest part of the T."""
        radius = AGENT_RADIUS + self.cfg.clearance + 1.0
        d = _dist_to_t(*agent_l)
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
        if norm < 1e-6:  # centre inside the T: leave through the nearest side of the cog
            direction = agent_l - self.cog
            norm = float(np.hypot(*direction)) or 1.0
        return agent_l + direction / norm * (radius - d + 1.0)

    def _choose(self, pose, agent_l: np.ndarray, cos2: np.ndarray) -> None:
        """Pick a contact among the well-aligned ones by approach length; set the path."""
        feasible = self._feasible(pose) & (cos2 >= self.cfg.min_cos2)
        if not feasible.any():
            feasible = self._feasible(pose) & (cos2 > 0)
        if not feasible.any():
            self.target_k, self.path = None, []
            return
        top = cos2[feasible].max()
        start = self._escape(agent_l)
        prefix = [start] if start is not agent_l else []
        for ratio in (self.cfg.select_ratio, 0.4, 0.0):
            eligible = np.flatnonzero(feasible & (cos2 >= ratio * top))
            options = []
            for k in eligible:
                length, path = self._plan(start, self.standoff[k], pose)
                if math.isfinite(length):
                    options.append((length, int(k), path))
            if options:
                break
        if not options:
            self.target_k, self.path = None, []
            return
        shortest = min(o[0] for o in options)
        if self.style == "multimodal":
            pool = [o for o in options if o[0] <= self.cfg.path_ratio * shortest + 20.0]
            _, k, path = pool[int(self.rng.integers(len(pool)))]
        else:
            # Shortest approach; among near-ties prefer the best aligned (deterministic order).
            pool = [o for o in options if o[0] <= shortest + 10.0]
            _, k, path = max(pool, key=lambda o: (cos2[o[1]], -o[0], -o[1]))
        self.target_k, self.path, self.pushing = k, prefix + path, False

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
                return np.clip(agent, 0.0, WORKSPACE)
        action = self._act(pose, agent)
        if self.style == "noisy":
            action = action + self.rng.normal(0.0, self.cfg.noise_std, size=2)
        return np.clip(action, 0.0, WORKSPACE)

    def _act(self, pose, agent: np.ndarray) -> np.ndarray:
        cfg = self.cfg
        agent_l = _to_local(pose, agent[None])[0]
        cos2, push_len = self._alignment(pose)
        best = float(cos2.max())
        k = self.target_k
        if k is not None and self.pushing:
            if cos2[k] < max(cfg.keep_ratio * best, cfg.min_cos2 * 0.5) or push_len[k] <= 0:
                k = None
        if k is None:
            self._choose(pose, agent_l, cos2)
            k = self.target_k
            if k is None:  # nothing reachable: back off from the block
                return _to_world(pose, self._escape(agent_l)[None])[0]
        if not self.pushing:
            while self.path and np.hypot(*(self.path[0] - agent_l)) < cfg.waypoint_tol:
                self.path.pop(0)
            if self.path:
                goal = self.path[0]
                step = goal - agent_l
                dist = float(np.hypot(*step))
                if dist > cfg.travel_step:
                    goal = agent_l + step / dist * cfg.travel_step
                return _to_world(pose, goal[None])[0]
            self.pushing = True
        push = min(float(push_len[k]), cfg.max_push)
        goal = self.agent_at[k] + self.force[k] * (cfg.lead * push)
        return _to_world(pose, goal[None])[0]


def _to_world(pose, pts: np.ndarray) -> np.ndarray:
    x, y, a = pose
    c, s = math.cos(a), math.sin(a)
    return np.stack([x + c * pts[:, 0] - s * pts[:, 1], y + s * pts[:, 0] + c * pts[:, 1]], 1)


def _to_local(pose, pts: np.ndarray) -> np.ndarray:
    x, y, a = pose
    c, s = math.cos(a), math.sin(a)
    dx, dy = pts[:, 0] - x, pts[:, 1] - y
    return np.stack([c * dx + s * dy, -s * dx + c * dy], 1)


def run_episode(env, expert: Expert, seed: int, max_steps: int | None = None) -> dict:
    """Roll the expert out from ``env.reset(seed=seed)``.

    Returns dict with ``obs`` (T+1, obs_dim), ``actions`` (T, 2), ``coverage`` (T,),
    ``success`` (bool), ``steps`` (int). Stops at success or the env's time limit.
    """
    obs, _ = env.reset(seed=seed)
    expert.reset()
    observations, actions, coverages = [obs], [], []
    success = False
    t = 0
    while True:
        action = expert.act(env)
        obs, _, terminated, truncated, info = env.step(action)
        observations.append(obs)
        actions.append(action)
        coverages.append(info["coverage"])
        t += 1
        if terminated or truncated or (max_steps is not None and t >= max_steps):
            success = bool(info["is_success"])
            break
    return {
        "obs": np.array(observations),
        "actions": np.array(actions),
        "coverage": np.array(coverages),
        "success": success,
        "steps": t,
    }
