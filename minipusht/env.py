"""Push-T in pymunk 7: push a T-shaped block onto a fixed goal pose with a round agent.

The physics reproduces Diffusion Policy's Push-T environment (also packaged as gym-pusht):
same workspace, walls, shapes, masses, PD controller, substeps and reset order, so that a
sequence of actions gives the same trajectory. Differences that do not touch the physics:

- coverage is computed exactly from the two convex boxes of each T (convex clipping in
  pure Python, goal boxes fixed once) instead of a general polygon library;
- the random initial state is drawn uniformly from the env's ``np_random``
  (agent in [50, 450]^2, block position in [100, 400]^2, angle in [-pi, pi));
- rendering is a small numpy rasteriser (no window, no pygame).

Coordinates are pixels with y pointing down in rendered images (row = y), as in the reference.

Why pymunk is pinned to 7.3.1 (``requirements.txt``): the trajectories are only the reference's
if Chipmunk solves contacts the same way. Under pymunk 7.3.1 every state of the reference
episodes in ``tests/data/pusht_reference.npz`` (recorded with gym-pusht 0.1.8 on pymunk 6.11)
is reproduced bit for bit; pymunk 7.4.0 changed the contact solution, and on those episodes
the block then drifts from the reference by up to tens of pixels once the agent pushes it
(``tests/test_minipusht_reference.py`` fails). Nothing in this file differs between the two.
"""

from __future__ import annotations

import math
from typing import Any

import gymnasium as gym
import numpy as np
import pymunk
from gymnasium import spaces

WORKSPACE = 512
WALL_RADIUS = 2.0
# Walls in the reference's order (shape order can change the contact solver's order).
WALLS = (((5, 506), (5, 5)), ((5, 5), (506, 5)), ((506, 5), (506, 506)), ((5, 506), (506, 506)))
AGENT_RADIUS = 15.0
AGENT_START = (256.0, 400.0)
BLOCK_START = (256.0, 300.0)
BLOCK_MASS = 1.0
# The T's two boxes in the block's frame: bar (120 x 30) and stem (30 x 90).
BAR = ((-60.0, 30.0), (60.0, 30.0), (60.0, 0.0), (-60.0, 0.0))
STEM = ((-15.0, 30.0), (-15.0, 120.0), (15.0, 120.0), (15.0, 30.0))
# The reference assigns `friction = 1` to the two *bodies*; Chipmunk only reads friction from
# shapes, whose default is 0, so the contacts it simulates are frictionless. We keep that.
CONTACT_FRICTION = 0.0
# PD controller and timing: control at 10 Hz, 10 physics substeps of 0.01 s.
K_P, K_V = 100.0, 20.0
DT = 0.01
SUBSTEPS = 10
CONTROL_HZ = 10
MAX_EPISODE_STEPS = 300
GOAL_POSE = (256.0, 256.0, math.pi / 4)
SUCCESS_THRESHOLD = 0.95
OBS_TYPES = ("state", "keypoints", "pixels")
PIXEL_OBS_SIZE = 96

# Each box as an axis-aligned rectangle (xmin, xmax, ymin, ymax) in the block frame.
BOX_RECTS = tuple(
    (min(p[0] for p in box), max(p[0] for p in box), min(p[1] for p in box), max(p[1] for p in box))
    for box in (BAR, STEM)
)
# Each box as (centre u, centre v, half width, half height) in the block frame.
_BOX_CENTRES = tuple(
    ((r[0] + r[1]) / 2, (r[2] + r[3]) / 2, (r[1] - r[0]) / 2, (r[3] - r[2]) / 2) for r in BOX_RECTS
)
GOAL_AREA = sum((r[1] - r[0]) * (r[3] - r[2]) for r in BOX_RECTS)  # 6300: the boxes do not overlap


# The 8 keypoints (box corners) in pymunk's vertex order, bar then stem.
T_CORNERS = np.array(
    [tuple(v) for box in (BAR, STEM) for v in pymunk.Poly(None, box).get_vertices()]
)


def block_center_of_gravity() -> tuple[float, float]:
    """Centre of gravity in the block frame: the mean of the two boxes' centroids, (0, 45)."""
    cx = [(r[0] + r[1]) / 2 for r in BOX_RECTS]
    cy = [(r[2] + r[3]) / 2 for r in BOX_RECTS]
    return (sum(cx) / 2, sum(cy) / 2)


def block_moment() -> float:
    """Moment of inertia used by the reference: the bar's ``moment_for_poly`` counted twice."""
    return 2.0 * pymunk.moment_for_poly(BLOCK_MASS, BAR)


def _clip_rect_area(poly: list[tuple[float, float]], rect: tuple[float, ...]) -> float:
    """Area of a convex polygon (list of (x, y)) clipped to an axis-aligned rectangle."""
    xmin, xmax, ymin, ymax = rect
    # Sutherland-Hodgman against the four sides; each pass keeps the side `sign * (coord - c) >= 0`.
    for axis, c, sign in ((0, xmin, 1.0), (0, xmax, -1.0), (1, ymin, 1.0), (1, ymax, -1.0)):
        out = []
        n = len(poly)
        if n == 0:
            return 0.0
        prev = poly[-1]
        dprev = sign * (prev[axis] - c)
        for cur in poly:
            dcur = sign * (cur[axis] - c)
            if dcur >= 0.0:
                if dprev < 0.0:
                    t = dprev / (dprev - dcur)
                    out.append((prev[0] + t * (cur[0] - prev[0]), prev[1] + t * (cur[1] - prev[1])))
                out.append(cur)
            elif dprev >= 0.0:
                t = dprev / (dprev - dcur)
                out.append((prev[0] + t * (cur[0] - prev[0]), prev[1] + t * (cur[1] - prev[1])))
            prev, dprev = cur, dcur
        poly = out
    if len(poly) < 3:
        return 0.0
    area = 0.0
    px, py = poly[-1]
    for x, y in poly:
        area += px * y - x * py
        px, py = x, y
    return abs(area) * 0.5


def coverage_of_pose(x: float, y: float, angle: float, goal=GOAL_POSE) -> float:
    """area(T at pose (x, y, angle) ∩ T at the goal pose) / area(T). Poses are of the body origin.

    The block is expressed in the goal's frame, where the goal T is two fixed axis-aligned
    rectangles; as the two boxes of a T do not overlap, the intersection area is the sum over
    the four (block box, goal box) pairs of convex clippings.
    """
    gx, gy, ga = goal
    da = angle - ga
    c, s = math.cos(da), math.sin(da)
    cg, sg = math.cos(ga), math.sin(ga)
    dx, dy = x - gx, y - gy
    ox, oy = cg * dx + sg * dy, -sg * dx + cg * dy  # block origin in the goal frame
    total = 0.0
    for box, (cu, cv, hu, hv) in zip((BAR, STEM), _BOX_CENTRES, strict=True):
        # Axis-aligned bounding box of the rotated block box, for a cheap rejection test.
        mx, my = ox + c * cu - s * cv, oy + s * cu + c * cv
        ex, ey = abs(c) * hu + abs(s) * hv, abs(s) * hu + abs(c) * hv
        poly = None
        for rect in BOX_RECTS:
            if mx + ex <= rect[0] or mx - ex >= rect[1] or my + ey <= rect[2] or my - ey >= rect[3]:
                continue
            if poly is None:
                poly = [(ox + c * u - s * v, oy + s * u + c * v) for u, v in box]
            total += _clip_rect_area(poly, rect)
    return total / GOAL_AREA


def reset_state_of(state) -> np.ndarray:
    """(5,) ``reset_to_state`` value that recreates the observed ``state`` [ax, ay, bx, by, angle].

    ``reset`` sets the block angle after its position, which rotates the block about its centre
    of gravity; this undoes that shift. Velocities are not part of the state: a reset starts at
    rest, so a state restored mid-episode differs from the original by the agent's velocity.
    """
    ax, ay, x, y, a = (float(v) for v in state)
    cx, cy = block_center_of_gravity()
    c, s = math.cos(a), math.sin(a)
    return np.array([ax, ay, x - cx + (c * cx - s * cy), y - cy + (s * cx + c * cy), a])


def t_polygons(x: float, y: float, angle: float) -> np.ndarray:
    """World corners of the T's two boxes at a body pose: (2, 4, 2), bar then stem."""
    c, s = math.cos(angle), math.sin(angle)
    local = np.array([BAR, STEM])
    rot = np.array([[c, -s], [s, c]])
    return local @ rot.T + np.array([x, y])


class PushTEnv(gym.Env):
    """Push-T: observation, action and reward as in the reference; see the module docstring.

    Args:
        obs_type: "state" -> [agent_x, agent_y, block_x, block_y, block_angle mod 2 pi] (5,);
            "keypoints" -> the T's 8 box corners (16,) then the agent position (2,);
            "pixels" -> a 96 x 96 RGB image (uint8).
        render_mode: "rgb_array" (the only mode) or None.
        render_size: side in pixels of the images returned by ``render()``.
        success_threshold: coverage that ends an episode as a success (reward = coverage over
            it, clipped to 1); 0.95 is the standard task, higher values a high-precision one.

    Action: the PD controller's target position for the agent, (2,) float64 in [0, 512]^2.
    An action outside that box is clipped to it (each coordinate), an action that is not two
    finite numbers raises ``ValueError``. gym-pusht (0.1.8) feeds any action straight into the
    PD controller, so a target of 1e6 px accelerates the agent through the walls and far
    outside the workspace; we clip instead, as gymnasium's ``ClipAction`` wrapper and the
    ``Box`` action space suggest, because no Push-T action outside the box is meaningful and a
    policy's stray output should not teleport the agent. Every action of gym-pusht's recorded
    reference lies in the box, where clipping changes nothing: the replay stays bit-exact
    (``tests/test_minipusht_reference.py``).
    ``info`` carries ``coverage``, ``is_success``, ``agent_pos``, ``agent_vel``, ``block_pose``.
    ``reset(options={"reset_to_state": [ax, ay, bx, by, theta]})`` starts from a given state
    with the reference's semantics (see ``_set_state``).
    """

    metadata = {"render_modes": ["rgb_array"], "render_fps": CONTROL_HZ}

    def __init__(
        self,
        obs_type: str = "state",
        render_mode: str | None = "rgb_array",
        render_size: int = 256,
        success_threshold: float = SUCCESS_THRESHOLD,
    ):
        super().__init__()
        if not 0.0 < success_threshold <= 1.0:
            raise ValueError(f"success_threshold must be in (0, 1], got {success_threshold}")
        self.success_threshold = float(success_threshold)
        if obs_type not in OBS_TYPES:
            raise ValueError(f"obs_type must be one of {OBS_TYPES}, got {obs_type!r}")
        if render_mode is not None and render_mode not in self.metadata["render_modes"]:
            raise ValueError(f"render_mode must be one of {self.metadata['render_modes']} or None")
        self.obs_type = obs_type
        self.render_mode = render_mode
        self.render_size = int(render_size)
        self.goal_pose = np.array(GOAL_POSE)
        ws = float(WORKSPACE)
        if obs_type == "state":
            self.observation_space = spaces.Box(
                low=np.zeros(5), high=np.array([ws, ws, ws, ws, 2 * np.pi]), dtype=np.float64
            )
        elif obs_type == "keypoints":
            self.observation_space = spaces.Box(low=0.0, high=ws, shape=(18,), dtype=np.float64)
        else:
            self.observation_space = spaces.Box(
                low=0, high=255, shape=(PIXEL_OBS_SIZE, PIXEL_OBS_SIZE, 3), dtype=np.uint8
            )
        self.action_space = spaces.Box(low=0.0, high=ws, shape=(2,), dtype=np.float64)
        self.space: pymunk.Space | None = None
        self.last_action: tuple[float, float] | None = None
        self._setup()

    # ----------------------------------------------------------------------------- physics
    def _setup(self) -> None:
        """Fresh pymunk space (a new one each reset, so no contact cache leaks across episodes)."""
        space = pymunk.Space()
        space.gravity = (0.0, 0.0)
        space.damping = 0.0  # bodies keep none of their velocity between substeps
        walls = []
        for a, b in WALLS:
            wall = pymunk.Segment(space.static_body, a, b, WALL_RADIUS)
            wall.friction = CONTACT_FRICTION
            walls.append(wall)
        space.add(*walls)

        agent = pymunk.Body(body_type=pymunk.Body.KINEMATIC)
        agent.position = AGENT_START
        agent_shape = pymunk.Circle(agent, AGENT_RADIUS)
        agent_shape.friction = CONTACT_FRICTION
        space.add(agent, agent_shape)

        block = pymunk.Body(BLOCK_MASS, block_moment())
        bar = pymunk.Poly(block, BAR)
        stem = pymunk.Poly(block, STEM)
        for shape in (bar, stem):
            shape.friction = CONTACT_FRICTION
        block.center_of_gravity = (bar.center_of_gravity + stem.center_of_gravity) / 2
        block.position = BLOCK_START
        block.angle = 0.0
        space.add(block, bar, stem)

        self.space, self.agent, self.block = space, agent, block

    def _set_state(self, state) -> None:
        """Reference order: agent position, block position, block angle, then one substep.

        Setting the angle after the position rotates the block about its centre of gravity,
        so the block origin ends up at ``(bx, by) + cog - R(theta) cog``, not at ``(bx, by)``
        (``reset_state`` gives the state that reproduces a pose exactly).
        """
        ax, ay, bx, by, theta = (float(v) for v in state)
        self.agent.position = (ax, ay)
        self.block.position = (bx, by)
        self.block.angle = theta
        self.space.step(DT)

    def reset_state(self) -> np.ndarray:
        """(5,) state that ``reset(options={"reset_to_state": ...})`` maps back to the current pose.

        Exact for the positions and angle up to float rounding, provided the substep that reset
        runs moves nothing (agent not touching the block).
        """
        (ax, ay), (x, y) = self.agent.position, self.block.position
        return reset_state_of([ax, ay, x, y, self.block.angle])

    def physics_step(self, target_x: float, target_y: float) -> None:
        """One control step (10 substeps) of the PD controller towards the target, no bookkeeping.

        The arithmetic (and its order) is the reference's, in float64:
        ``acc = K_P (target - pos) + K_V (0 - vel); vel += acc * DT; space.step(DT)``.
        """
        agent, space = self.agent, self.space
        for _ in range(SUBSTEPS):
            px, py = agent.position
            vx, vy = agent.velocity
            acc_x = K_P * (target_x - px) + K_V * (0.0 - vx)
            acc_y = K_P * (target_y - py) + K_V * (0.0 - vy)
            agent.velocity = (vx + acc_x * DT, vy + acc_y * DT)
            space.step(DT)

    # ----------------------------------------------------------------------------- gym API
    def reset(self, *, seed: int | None = None, options: dict[str, Any] | None = None):
        super().reset(seed=seed)
        self._setup()
        state = None if options is None else options.get("reset_to_state")
        if state is None:
            state = self.np_random.uniform(
                low=[50.0, 50.0, 100.0, 100.0, -np.pi], high=[450.0, 450.0, 400.0, 400.0, np.pi]
            )
        else:
            state = np.asarray(state, dtype=np.float64)
            if state.shape != (5,) or not np.all(np.isfinite(state)):
                raise ValueError(f"reset_to_state must be 5 finite numbers, got {state!r}")
        self._set_state(state)
        self.last_action = None
        coverage = self.coverage()
        info = self._info(coverage)
        return self._obs(), info

    def step(self, action):
        action = np.asarray(action)
        if action.shape != (2,):
            raise ValueError(f"action must have shape (2,), got {action.shape}")
        target_x, target_y = float(action[0]), float(action[1])
        if not (math.isfinite(target_x) and math.isfinite(target_y)):
            raise ValueError(f"action must be finite, got {action}")
        high = float(WORKSPACE)  # the action space's box, [0, 512]^2: see the class docstring
        target_x, target_y = min(max(target_x, 0.0), high), min(max(target_y, 0.0), high)
        self.last_action = (target_x, target_y)
        self.physics_step(target_x, target_y)
        coverage = self.coverage()
        reward = min(max(coverage / self.success_threshold, 0.0), 1.0)
        terminated = coverage > self.success_threshold
        return self._obs(), reward, terminated, False, self._info(coverage)

    def coverage(self) -> float:
        """Fraction of the goal T covered by the block, in [0, 1]."""
        x, y = self.block.position
        return coverage_of_pose(x, y, self.block.angle)

    def _info(self, coverage: float) -> dict[str, Any]:
        x, y = self.block.position
        ax, ay = self.agent.position
        vx, vy = self.agent.velocity
        return {
            "coverage": coverage,
            "is_success": coverage > self.success_threshold,
            "agent_pos": np.array((ax, ay)),
            "agent_vel": np.array((vx, vy)),
            "block_pose": np.array((x, y, self.block.angle)),
        }

    def keypoints(self) -> np.ndarray:
        """(8, 2) world corners of the bar then the stem (pymunk's vertex order)."""
        x, y = self.block.position
        a = self.block.angle
        c, s = math.cos(a), math.sin(a)
        rot = np.array([[c, -s], [s, c]])
        return T_CORNERS @ rot.T + np.array([x, y])

    def _obs(self) -> np.ndarray:
        if self.obs_type == "state":
            ax, ay = self.agent.position
            bx, by = self.block.position
            return np.array([ax, ay, bx, by, self.block.angle % (2 * np.pi)])
        if self.obs_type == "keypoints":
            return np.concatenate([self.keypoints().ravel(), np.array(self.agent.position)])
        return self._draw(PIXEL_OBS_SIZE, draw_action=False)

    def render(self):
        if self.render_mode is None:
            gym.logger.warn("render() called with render_mode=None")
            return None
        return self._draw(self.render_size, draw_action=True)

    def _draw(self, size: int, draw_action: bool) -> np.ndarray:
        x, y = self.block.position
        agent = np.array(self.agent.position)
        action = self.last_action if draw_action else None
        return draw_scene(size, (x, y, self.block.angle), agent, action)


# ------------------------------------------------------------------------------------ drawing
COLORS = {
    "background": (255, 255, 255),
    "goal": (144, 238, 144),
    "block": (119, 136, 153),
    "agent": (65, 105, 225),
    "wall": (211, 211, 211),
    "action": (230, 30, 30),
}


def _fill_convex(img: np.ndarray, px: np.ndarray, py: np.ndarray, poly: np.ndarray, color) -> None:
    """Paint the pixels whose centres (px, py in world units) lie in a convex polygon (4, 2)."""
    inside = np.ones(px.shape, dtype=bool)
    n = len(poly)
    area2 = sum(
        poly[i, 0] * poly[(i + 1) % n, 1] - poly[(i + 1) % n, 0] * poly[i, 1] for i in range(n)
    )
    orient = 1.0 if area2 > 0 else -1.0
    for i in range(n):
        (x0, y0), (x1, y1) = poly[i], poly[(i + 1) % n]
        inside &= orient * ((x1 - x0) * (py - y0) - (y1 - y0) * (px - x0)) >= 0
    img[inside] = color


def draw_scene(
    size: int,
    block_pose: tuple[float, float, float],
    agent_pos: np.ndarray,
    action: np.ndarray | None = None,
    goal_pose: tuple[float, float, float] = GOAL_POSE,
) -> np.ndarray:
    """(size, size, 3) uint8 image: walls, goal T, block T, agent, last action (a cross)."""
    img = np.empty((size, size, 3), dtype=np.uint8)
    img[:] = COLORS["background"]
    scale = WORKSPACE / size
    centres = (np.arange(size) + 0.5) * scale
    px, py = np.meshgrid(centres, centres)  # row index = y
    for poly in t_polygons(*goal_pose):
        _fill_convex(img, px, py, poly, COLORS["goal"])
    for poly in t_polygons(*block_pose):
        _fill_convex(img, px, py, poly, COLORS["block"])
    ax, ay = agent_pos
    img[(px - ax) ** 2 + (py - ay) ** 2 <= AGENT_RADIUS**2] = COLORS["agent"]
    lo, hi = 5 - WALL_RADIUS, 506 + WALL_RADIUS
    wall = ((px <= 5 + WALL_RADIUS) | (px >= 506 - WALL_RADIUS)) & (py >= lo) & (py <= hi)
    wall |= ((py <= 5 + WALL_RADIUS) | (py >= 506 - WALL_RADIUS)) & (px >= lo) & (px <= hi)
    img[wall] = COLORS["wall"]
    if action is not None and all(0.0 <= a < WORKSPACE for a in action):
        ix, iy = int(action[0] / scale), int(action[1] / scale)
        arm = max(2, size // 48)
        thick = max(0, size // 256)
        rows = slice(max(iy - thick, 0), iy + thick + 1)
        cols = slice(max(ix - thick, 0), ix + thick + 1)
        img[rows, max(ix - arm, 0) : ix + arm + 1] = COLORS["action"]
        img[max(iy - arm, 0) : iy + arm + 1, cols] = COLORS["action"]
    return img
