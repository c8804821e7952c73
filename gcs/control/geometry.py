"""Plane geometry for the avoidance planner: segments against discs, tangents, arcs.

Pure numpy, local frame (x east, y north), metres and radians. A path that travels
around a circle does so with an *orientation*: ``+1`` counter-clockwise (the centre on
the traveller's left), ``-1`` clockwise (the centre on the right). Points are circles
of radius 0, so one tangent formula serves point-circle and circle-circle legs.
"""
from __future__ import annotations

import math

import numpy as np
from numpy.typing import ArrayLike, NDArray

Array = NDArray[np.float64]


def left_normal(u: Array) -> Array:
    """``u`` turned a quarter turn counter-clockwise (same length)."""
    return np.array([-u[1], u[0]])


def segment_point_distance(a: ArrayLike, b: ArrayLike, c: ArrayLike) -> Array:
    """Distance (m) from points ``c`` (Z, 2) to each segment ``a[i] -> b[i]`` (M, 2).

    Returns (M, Z). Vectorised over both; a zero-length segment is its point.
    """
    a = np.atleast_2d(np.asarray(a, dtype=float))
    b = np.atleast_2d(np.asarray(b, dtype=float))
    c = np.atleast_2d(np.asarray(c, dtype=float))
    ab = b - a  # (M, 2)
    ll = np.einsum("md,md->m", ab, ab)  # (M,)
    ac = c[None, :, :] - a[:, None, :]  # (M, Z, 2)
    t = np.einsum("mzd,md->mz", ac, ab) / np.where(ll > 0, ll, 1.0)[:, None]
    t = np.clip(t, 0.0, 1.0)
    nearest = a[:, None, :] + t[..., None] * ab[:, None, :]
    return np.linalg.norm(c[None, :, :] - nearest, axis=-1)


def polyline_clearance(points: ArrayLike, centres: ArrayLike, radii: ArrayLike) -> float:
    """Smallest ``distance - radius`` (m) from a polyline (K >= 1 points) to any disc.

    Negative: the polyline enters a disc. ``inf`` when there are no discs.
    """
    p = np.atleast_2d(np.asarray(points, dtype=float))
    c = np.asarray(centres, dtype=float).reshape(-1, 2)
    r = np.asarray(radii, dtype=float).reshape(-1)
    if c.shape[0] == 0:
        return math.inf
    if p.shape[0] == 1:
        d = np.linalg.norm(c - p[0], axis=1)[None, :]
    else:
        d = segment_point_distance(p[:-1], p[1:], c)
    return float(np.min(d - r[None, :]))


def tangent(c1: Array, r1: float, o1: int, c2: Array, r2: float, o2: int) -> tuple[Array, Array] | None:
    """The directed common tangent leaving circle 1 and arriving on circle 2.

    The traveller goes round circle 1 with orientation ``o1``, leaves it at ``T1``, flies
    straight to ``T2`` and goes on round circle 2 with orientation ``o2``. A point is a
    circle of radius 0 (its orientation does not matter). Returns ``(T1, T2)`` or None
    when no such tangent exists (one circle overlaps the other for a crossing tangent,
    or contains it).
    """
    d_vec = c2 - c1
    d = math.hypot(d_vec[0], d_vec[1])
    k = o2 * r2 - o1 * r1
    if d <= abs(k) or d == 0.0:
        return None
    s = math.sqrt(d * d - k * k)
    e = d_vec / d
    u = (s * e - k * left_normal(e)) / d  # unit direction T1 -> T2
    n = left_normal(u)
    return c1 - o1 * r1 * n, c2 - o2 * r2 * n


def sweep(phi_from: float, phi_to: float, orientation: int) -> float:
    """Angle (rad, in [0, 2 pi)) swept going from ``phi_from`` to ``phi_to`` with ``orientation``."""
    return (orientation * (phi_to - phi_from)) % (2.0 * math.pi)


def arc_vertices(centre: Array, radius: float, phi_from: float, swept: float, orientation: int, max_step_rad: float) -> Array:
    """Waypoints (m, 2) that replace an arc so that every chord stays outside the disc.

    The arc is cut into ``m = ceil(swept / max_step_rad)`` equal pieces of angle ``delta``;
    the waypoints are the vertices of the circumscribed polygon, at radius
    ``radius / cos(delta / 2)`` midway between the cut angles. Each leg between them
    (and the tangent legs coming in and going out, which pass through the first and last
    vertex) touches the circle at one point and is outside it elsewhere. A zero arc is
    the tangent point itself.
    """
    if swept <= 1e-9:
        return (centre + radius * np.array([math.cos(phi_from), math.sin(phi_from)]))[None, :]
    m = max(1, math.ceil(swept / max_step_rad - 1e-9))
    delta = swept / m
    rv = radius / math.cos(delta / 2.0)
    ang = phi_from + orientation * (np.arange(m) + 0.5) * delta
    return centre + rv * np.stack([np.cos(ang), np.sin(ang)], axis=1)


def segments_cross(p1: ArrayLike, p2: ArrayLike, q1: ArrayLike, q2: ArrayLike, tol: float = 1e-9) -> bool:
    """Do closed segments ``p1-p2`` and ``q1-q2`` share a point (touching counts)?"""
    p1, p2, q1, q2 = (np.asarray(v, dtype=float) for v in (p1, p2, q1, q2))

    def orient(a: Array, b: Array, c: Array) -> float:
        return float((b[0] - a[0]) * (c[1] - a[1]) - (b[1] - a[1]) * (c[0] - a[0]))

    d1, d2 = orient(q1, q2, p1), orient(q1, q2, p2)
    d3, d4 = orient(p1, p2, q1), orient(p1, p2, q2)
    if ((d1 > tol and d2 < -tol) or (d1 < -tol and d2 > tol)) and ((d3 > tol and d4 < -tol) or (d3 < -tol and d4 > tol)):
        return True
    # Touching or collinear: some endpoint lies on the other segment.
    for a, b, p in ((q1, q2, p1), (q1, q2, p2), (p1, p2, q1), (p1, p2, q2)):
        if float(segment_point_distance(a, b, p)[0, 0]) <= tol:
            return True
    return False


def polylines_cross(a: ArrayLike, b: ArrayLike) -> bool:
    """Does polyline ``a`` (K, 2) share a point with polyline ``b`` (L, 2)? Bounding boxes first."""
    a = np.atleast_2d(np.asarray(a, dtype=float))
    b = np.atleast_2d(np.asarray(b, dtype=float))
    for i in range(len(a) - 1):
        lo_a, hi_a = np.minimum(a[i], a[i + 1]), np.maximum(a[i], a[i + 1])
        for j in range(len(b) - 1):
            lo_b, hi_b = np.minimum(b[j], b[j + 1]), np.maximum(b[j], b[j + 1])
            if np.any(hi_a < lo_b) or np.any(hi_b < lo_a):
                continue
            if segments_cross(a[i], a[i + 1], b[j], b[j + 1]):
                return True
    return False


def crossing_pairs(polylines: list[Array], tol: float = 1e-9) -> list[tuple[int, int]]:
    """Pairs ``(i, j)``, ``i < j``, of polylines that share a point (touching counts).

    Vectorised over all legs at once: O(L^2) memory in the total number of legs L.
    """
    a_list, b_list, own_list = [], [], []
    for k, pl in enumerate(polylines):
        pl = np.atleast_2d(np.asarray(pl, dtype=float))
        if len(pl) >= 2:
            a_list.append(pl[:-1])
            b_list.append(pl[1:])
            own_list.append(np.full(len(pl) - 1, k))
    if not a_list:
        return []
    a, b, own = np.vstack(a_list), np.vstack(b_list), np.concatenate(own_list)

    def orient(p: Array, q: Array, r: Array) -> Array:  # p, q: (L, 2) as rows; r: (L, 2) as columns
        return (q[:, None, 0] - p[:, None, 0]) * (r[None, :, 1] - p[:, None, 1]) - (q[:, None, 1] - p[:, None, 1]) * (
            r[None, :, 0] - p[:, None, 0]
        )

    d1, d2 = orient(a, b, a), orient(a, b, b)  # [m, l]: leg l's ends against leg m's line
    proper = (d1 * d2 < -tol * tol) & (d1.T * d2.T < -tol * tol)
    touch = np.zeros_like(proper)
    for ends in (a, b):
        dist = segment_point_distance(a, b, ends)  # [m, l]: leg l's end to leg m
        touch |= dist <= tol
    hit = proper | touch | touch.T
    li, lj = np.nonzero(hit)
    pairs = {(int(min(own[x], own[y])), int(max(own[x], own[y]))) for x, y in zip(li, lj) if own[x] != own[y]}
    return sorted(pairs)


def polyline_clear(points: Array, discs: list[tuple[float, float, float]]) -> bool:
    """Is the polyline (K >= 2 points) outside every disc ``(x, y, radius)``? (touching is outside)

    Plain floats: for the planner's many tiny checks numpy's per-call cost would dominate.
    """
    pts = points.tolist()
    for (ax, ay), (bx, by) in zip(pts[:-1], pts[1:]):
        dx, dy = bx - ax, by - ay
        ll = dx * dx + dy * dy
        for cx, cy, r in discs:
            t = ((cx - ax) * dx + (cy - ay) * dy) / ll if ll > 0.0 else 0.0
            t = 0.0 if t < 0.0 else 1.0 if t > 1.0 else t
            ex, ey = ax + t * dx - cx, ay + t * dy - cy
            if ex * ex + ey * ey < r * r:
                return False
    return True


def straight_exits(p: ArrayLike, centres: ArrayLike, radii: ArrayLike, directions: ArrayLike) -> Array:
    """For each unit direction (K, 2): how far (m) a straight line from ``p`` runs before it
    is outside every disc (0 where ``p`` is outside them all). Along a ray each disc covers
    an interval; the answer is the end of the run of overlapping intervals that holds 0, so
    a line that leaves one disc inside a neighbour goes on through the neighbour."""
    u = np.asarray(directions, dtype=float).reshape(-1, 2)
    rel = np.asarray(centres, dtype=float).reshape(-1, 2) - np.asarray(p, dtype=float).reshape(1, 2)
    r = np.asarray(radii, dtype=float).reshape(-1)
    along = u @ rel.T  # (K, Z): the centre's coordinate along each ray
    half2 = r[None, :] ** 2 - (np.sum(rel**2, axis=1)[None, :] - along**2)
    hit = half2 > 0.0
    half = np.sqrt(np.where(hit, half2, 0.0))
    t_in, t_out = along - half, along + half
    t = np.zeros(len(u))
    for _ in range(len(r) + 1):
        cover = hit & (t_in <= t[:, None]) & (t_out > t[:, None])
        if not cover.any():
            break
        t = np.where(cover.any(axis=1), np.max(np.where(cover, t_out, -np.inf), axis=1), t)
    return t


def unit_directions(n: int = 72) -> Array:
    """``n`` unit vectors evenly round the circle (n, 2)."""
    a = np.arange(n) * (2.0 * math.pi / n)
    return np.stack([np.cos(a), np.sin(a)], axis=1)
