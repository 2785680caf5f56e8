"""The scripted expert's geometry, in the block frame unless said: distances between points,
segments and the T's boxes (``BOX_RECTS``), the candidate contacts and the visibility graph's
waypoints of an ``expert.ExpertConfig``, pure pursuit along a path, and the block-frame maps.
"""

from __future__ import annotations

import math

import numpy as np

from minipusht.env import AGENT_RADIUS, BOX_RECTS


def wrap(angle: float) -> float:
    return (angle + math.pi) % (2 * math.pi) - math.pi


def point_rect_dist(x: float, y: float, rect) -> float:
    x0, x1, y0, y1 = rect
    dx = max(x0 - x, 0.0, x - x1)
    dy = max(y0 - y, 0.0, y - y1)
    return math.hypot(dx, dy)


def point_seg_dist(px, py, ax, ay, bx, by) -> float:
    ux, uy = bx - ax, by - ay
    den = ux * ux + uy * uy
    t = 0.0 if den == 0.0 else min(max(((px - ax) * ux + (py - ay) * uy) / den, 0.0), 1.0)
    return math.hypot(px - ax - t * ux, py - ay - t * uy)


def seg_hits_rect(ax, ay, bx, by, rect) -> bool:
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


def seg_rect_dist(ax, ay, bx, by, rect) -> float:
    if seg_hits_rect(ax, ay, bx, by, rect):
        return 0.0
    x0, x1, y0, y1 = rect
    d = min(point_rect_dist(ax, ay, rect), point_rect_dist(bx, by, rect))
    for cx, cy in ((x0, y0), (x0, y1), (x1, y0), (x1, y1)):
        d = min(d, point_seg_dist(cx, cy, ax, ay, bx, by))
    return d


def seg_clear(a, b, radius: float) -> bool:
    """True if segment a-b (block frame) stays at least ``radius`` from the T."""
    return all(seg_rect_dist(a[0], a[1], b[0], b[1], r) >= radius for r in BOX_RECTS)


def dist_to_t(x: float, y: float) -> float:
    return min(point_rect_dist(x, y, r) for r in BOX_RECTS)


def candidates(cfg):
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


def graph_nodes(cfg) -> np.ndarray:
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


def seg_dist_many(p: np.ndarray, a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Distance from point p (2,) to each segment a[i]-b[i] ((K, 2) arrays)."""
    ab = b - a
    t = np.clip(((p - a) * ab).sum(1) / np.maximum((ab * ab).sum(1), 1e-12), 0.0, 1.0)
    closest = a + t[:, None] * ab
    return np.hypot(*(p - closest).T)


def passed(point: np.ndarray, a: np.ndarray, b: np.ndarray, tol: float) -> bool:
    """True once ``point`` is on the segment a-b (within ``tol``), past waypoint ``a``."""
    ahead = float(np.dot(point - a, b - a)) > 0.0
    return ahead and point_seg_dist(*point, *a, *b) < tol


def pursuit(start: np.ndarray, path: list[np.ndarray], distance: float) -> np.ndarray:
    """The point ``distance`` along the polyline start -> path[0] -> path[1] ... (or its end)."""
    here = start
    for waypoint in path:
        seg = waypoint - here
        length = float(np.hypot(*seg))
        if length >= distance:
            return here + seg * (distance / length)
        distance -= length
        here = waypoint
    return here


def to_world(pose, pts: np.ndarray) -> np.ndarray:
    x, y, a = pose
    c, s = math.cos(a), math.sin(a)
    return np.stack([x + c * pts[:, 0] - s * pts[:, 1], y + s * pts[:, 0] + c * pts[:, 1]], 1)


def to_local(pose, pts: np.ndarray) -> np.ndarray:
    x, y, a = pose
    c, s = math.cos(a), math.sin(a)
    dx, dy = pts[:, 0] - x, pts[:, 1] - y
    return np.stack([c * dx + s * dy, -s * dx + c * dy], 1)
