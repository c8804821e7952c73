"""When a safe path is worth replacing by a shorter one, and where the new one may start.

Pure numpy, local metres. Early zones are wide (the estimate is far and uncertain) and
the path planned round them is safe but long; as the estimate sharpens the zones shrink
and a path planned now would be shorter. The controller (``gcs.control.controller``)
re-plans the swarm every ``tighten_interval_s`` and hands each vehicle the new path only
when it pays (``worth_it``: shorter by the upload's price) and never when it would turn
the vehicle back (``keeps_on``): a vehicle whose path is safe is never sent backwards.

The new path starts from ``lead_point``: where the vehicle will be on its old path when
the new mission lands (the reaction distance ahead). A mission replaced in flight is
flown from its first waypoint, so that waypoint must lie ahead both of the lead point
and of where the vehicle is now, and the straight leg from here to it must be safe.
"""
from __future__ import annotations

import math

import numpy as np
from numpy.typing import ArrayLike, NDArray

Array = NDArray[np.float64]

# A new path's first leg within this angle of the old heading keeps the vehicle going on (rad):
# anything wider has it fly back against where it was going.
MAX_TURN_RAD = math.radians(90.0)


def lead_point(here: ArrayLike, ahead: ArrayLike, lead_m: float) -> tuple[Array, Array]:
    """The point ``lead_m`` along the polyline from ``here`` through ``ahead``, and the unit
    heading there (the end of the path and its last heading when it is shorter)."""
    pts = np.vstack([np.asarray(here, dtype=float).reshape(1, 2), np.asarray(ahead, dtype=float).reshape(-1, 2)])
    left = max(float(lead_m), 0.0)
    heading = np.array([0.0, 0.0])
    for a, b in zip(pts[:-1], pts[1:]):
        seg = float(np.linalg.norm(b - a))
        if seg < 1e-9:
            continue
        heading = (b - a) / seg
        if left <= seg:
            return a + heading * left, heading
        left -= seg
    return pts[-1].copy(), heading


def heading_from(here: ArrayLike, ahead: ArrayLike) -> Array:
    """Unit direction from ``here`` to the first waypoint of ``ahead`` not on top of it (zero if none)."""
    h = np.asarray(here, dtype=float).reshape(2)
    for w in np.asarray(ahead, dtype=float).reshape(-1, 2):
        d = w - h
        n = float(np.linalg.norm(d))
        if n > 1e-6:
            return d / n
    return np.zeros(2)


def keeps_on(start: ArrayLike, heading: ArrayLike, path: ArrayLike, max_turn_rad: float = MAX_TURN_RAD) -> bool:
    """Does the first leg from ``start`` to ``path[0]`` turn less than ``max_turn_rad`` from
    ``heading``? (A vehicle standing still, zero heading, may go anywhere.)"""
    u = np.asarray(heading, dtype=float).reshape(2)
    if float(np.linalg.norm(u)) < 1e-9:
        return True
    first = heading_from(start, path)
    if float(np.linalg.norm(first)) < 1e-9:
        return True
    return float(np.dot(first, u)) >= math.cos(max_turn_rad) * float(np.linalg.norm(u))


def worth_it(old_m: float, new_m: float, min_gain_m: float, min_share: float) -> bool:
    """Is ``new_m`` shorter than ``old_m`` by at least ``min_gain_m`` and ``min_share`` of it?"""
    gain = old_m - new_m
    return gain >= min_gain_m and gain >= min_share * old_m
