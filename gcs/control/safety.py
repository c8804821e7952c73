"""The last check before a plan goes to a vehicle: reasons it must not be sent.

Pure numpy, local frame (x east, y north, metres). ``check_plan`` returns one line per
problem (empty list: send it). The planner's own paths pass by construction; this is
the independent check, so it shares no code with the planner but the geometry helpers
(the segment test, the straight way out of overlapping discs).
"""
from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

import numpy as np
from numpy.typing import ArrayLike, NDArray

from gcs.control.geometry import segment_point_distance, segments_cross, straight_exits, unit_directions
from gcs.control.planner import Zone

Array = NDArray[np.float64]

# A first leg out of overlapping zones may be this many times the shortest straight way out
# of them, plus this (m: the plan pad and standoff beyond the edge), and no longer.
EXIT_SLACK = 2.0
EXIT_PAD_M = 20.0


@dataclass(frozen=True)
class Geofence:
    """Where plans may go (m, local frame): a box, and optionally a polygon inside it.

    ``polygon``: vertices (x, y) in order, either winding, at least three; the plan must
    stay inside both the box and the polygon. Leave the box at its infinite defaults
    for a polygon-only fence.
    """

    x_min: float = -math.inf
    x_max: float = math.inf
    y_min: float = -math.inf
    y_max: float = math.inf
    polygon: tuple[tuple[float, float], ...] = ()

    def __post_init__(self) -> None:
        if not (self.x_min < self.x_max and self.y_min < self.y_max):
            raise ValueError(f"geofence box is empty: x {self.x_min}..{self.x_max}, y {self.y_min}..{self.y_max}")
        if self.polygon and len(self.polygon) < 3:
            raise ValueError(f"geofence polygon needs at least 3 vertices, got {len(self.polygon)}")

    @classmethod
    def coerce(cls, fence: Any) -> Geofence | None:
        """A ``Geofence`` from itself or anything with ``min_x/max_x/min_y/max_y`` (the GCS config's box)."""
        if fence is None or isinstance(fence, Geofence):
            return fence
        return cls(float(fence.min_x), float(fence.max_x), float(fence.min_y), float(fence.max_y))

    def contains(self, p: Array) -> bool:
        """Is point ``p`` inside (the boundary counts as inside)?"""
        x, y = float(p[0]), float(p[1])
        if not (self.x_min <= x <= self.x_max and self.y_min <= y <= self.y_max):
            return False
        return not self.polygon or _in_polygon(x, y, np.asarray(self.polygon, dtype=float))

    def leg_leaves(self, a: Array, b: Array) -> bool:
        """Does the leg ``a -> b`` between two inside points cross the polygon's edge?

        (The box is convex: a leg between inside points stays inside it.)"""
        if not self.polygon:
            return False
        poly = np.asarray(self.polygon, dtype=float)
        nxt = np.roll(poly, -1, axis=0)
        for p, q in zip(poly, nxt):
            if segments_cross(a, b, p, q, tol=0.0) and not _on_segment(a, p, q) and not _on_segment(b, p, q):
                return True
        return False


def _in_polygon(x: float, y: float, poly: Array) -> bool:
    """Even-odd rule; points on an edge count as inside."""
    pt = np.array([x, y])
    nxt = np.roll(poly, -1, axis=0)
    if np.any(segment_point_distance(poly, nxt, pt)[:, 0] <= 1e-9):
        return True
    inside = False
    for (x1, y1), (x2, y2) in zip(poly, nxt):
        if (y1 > y) != (y2 > y) and x < x1 + (y - y1) * (x2 - x1) / (y2 - y1):
            inside = not inside
    return inside


def _on_segment(p: Array, a: Array, b: Array) -> bool:
    return float(segment_point_distance(a, b, p)[0, 0]) <= 1e-9


def check_plan(path: ArrayLike, zones: list[Zone], geofence: Any = None) -> list[str]:
    """Reasons the polyline ``path`` (M, 2) must not be flown; empty when it may.

    Checked: every value finite; no waypoint inside a zone and no leg entering one
    (segment-disc distance below the radius); every waypoint inside the geofence and no
    leg leaving a polygon fence. One exception, so that the planner's way out of a zone
    passes: the *first* point may lie inside a zone when the first leg leads straight
    out of it (the distance to that centre grows along the leg and ends outside), or out
    of every zone at once, not much longer than the shortest straight way out (where
    zones overlap: ``_leaves_them_all``). Pass
    the vehicle's position as the first row to check the leg it is about to fly.
    ``geofence``: a ``Geofence``, an object with ``min_x/max_x/min_y/max_y``, or None.
    """
    pts = np.asarray(path, dtype=float)
    if pts.ndim != 2 or pts.shape[1] != 2 or len(pts) == 0:
        return [f"path: expected an (M, 2) array of waypoints, got shape {pts.shape}"]
    bad = np.flatnonzero(~np.all(np.isfinite(pts), axis=1))
    if len(bad):
        return [f"waypoint {int(i)} is not finite: {pts[i].tolist()}" for i in bad]
    reasons = _zone_reasons(pts, zones)
    fence = Geofence.coerce(geofence)
    if fence is not None:
        reasons += _fence_reasons(pts, fence)
    return reasons


def _zone_reasons(pts: Array, zones: list[Zone]) -> list[str]:
    out: list[str] = []
    out_of_all = _leaves_them_all(pts, zones)
    for j, z in enumerate(zones):
        c = np.array([z.x, z.y])
        where = f"danger zone {j} (centre ({z.x:.1f}, {z.y:.1f}), radius {z.radius_m:.1f} m)"
        d_pts = np.linalg.norm(pts - c, axis=1)
        exits = out_of_all or _leaves_straight(pts, c, z.radius_m)
        for i in np.flatnonzero(d_pts < z.radius_m):
            if not (i == 0 and exits):
                out.append(f"waypoint {int(i)} ({pts[i, 0]:.1f}, {pts[i, 1]:.1f}) is inside {where}")
        if len(pts) > 1:
            d_legs = segment_point_distance(pts[:-1], pts[1:], c)[:, 0]
            for i in np.flatnonzero(d_legs < z.radius_m):
                if not (i == 0 and exits) and d_pts[i] >= z.radius_m and d_pts[i + 1] >= z.radius_m:
                    out.append(f"leg {int(i)}->{int(i) + 1} passes {z.radius_m - d_legs[i]:.1f} m inside {where}")
    return out


def _leaves_straight(pts: Array, c: Array, r: float) -> bool:
    """Does the first leg start inside the disc and lead out of it, getting ever farther?"""
    if len(pts) < 2 or np.linalg.norm(pts[0] - c) >= r or np.linalg.norm(pts[1] - c) < r:
        return False
    return float(np.dot(pts[1] - pts[0], pts[0] - c)) >= 0.0


def _leaves_them_all(pts: Array, zones: list[Zone]) -> bool:
    """Does the first leg start inside zones and end outside every zone, no longer than
    ``EXIT_SLACK`` times the shortest straight way out of them (plus ``EXIT_PAD_M``)? Where
    zones overlap no leg may lead away from every centre it starts in (a radial exit out of
    one ends in the next), and the vehicle must still be let out; a leg across a zone, out
    of its far side, is still refused by the length. Such a leg is excused for every zone,
    those the start is not in too (the planner's way out runs on through an overlapping
    neighbour), so within that length it may also cross a zone it meets after leaving."""
    if len(pts) < 2 or not zones:
        return False
    c = np.array([[z.x, z.y] for z in zones], dtype=float)
    r = np.array([z.radius_m for z in zones], dtype=float)
    if np.all(np.linalg.norm(c - pts[0], axis=1) >= r) or np.any(np.linalg.norm(c - pts[1], axis=1) < r):
        return False
    shortest = float(np.min(straight_exits(pts[0], c, r, unit_directions())))
    return float(np.linalg.norm(pts[1] - pts[0])) <= EXIT_SLACK * shortest + EXIT_PAD_M


def _fence_reasons(pts: Array, fence: Geofence) -> list[str]:
    out = [
        f"waypoint {i} ({p[0]:.1f}, {p[1]:.1f}) is outside the geofence"
        for i, p in enumerate(pts)
        if not fence.contains(p)
    ]
    for i in range(len(pts) - 1):
        if fence.contains(pts[i]) and fence.contains(pts[i + 1]) and fence.leg_leaves(pts[i], pts[i + 1]):
            out.append(f"leg {i}->{i + 1} leaves the geofence")
    return out
