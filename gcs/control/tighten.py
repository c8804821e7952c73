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
from dataclasses import replace
from typing import Any

import numpy as np
from numpy.typing import ArrayLike, NDArray

from gcs.control import planner, safety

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


def shorter_missions(ctl: Any, flying: list[Any], alerts: list[str]) -> list[Any]:
    """The tightening pass of the controller ``ctl`` (``gcs.control.controller``) over the
    vehicles ``flying`` (``VehicleView``): the swarm planned jointly from each vehicle's
    lead point (``lead_point``, the reaction distance and the plan pad ahead), and a
    ``MissionRequest`` (reason ``"tighten"``, not urgent) for each vehicle that is not being
    uploaded to, flies the mission it was last sent, and whose new path is shorter by enough
    (``worth_it``), keeps it going on from the lead point and from where it is (``keeps_on``),
    and passes the safety checks from where it is now."""
    p = ctl.params
    lead_m = ctl.reaction_m + p.plan_pad_m
    slotted = [v for v in flying if v.sysid in ctl.goals]
    leads, heads = [], {}
    for v in slotted:
        ahead = ctl.remaining(v)
        if ahead is None or not len(ahead):
            leads.append(v)
            continue
        pt, heads[v.sysid] = lead_point((v.x, v.y), ahead, lead_m)
        leads.append(replace(v, x=float(pt[0]), y=float(pt[1])))
    joint = ctl.joint_paths(leads, [])
    if joint is None:
        return []
    paths, zones = joint
    out = []
    for v, lead, path in zip(slotted, leads, paths):
        if v.busy or v.sysid not in heads or v.mission_version != ctl.versions.get(v.sysid):
            continue
        here, start, ahead = np.array([v.x, v.y]), np.array([lead.x, lead.y]), ctl.remaining(v)
        new_m = float(np.linalg.norm(start - here)) + planner.path_length(start, path)
        if not worth_it(planner.path_length(here, ahead), new_m, p.tighten_gain_m, p.tighten_share):
            continue
        if not (keeps_on(start, heads[v.sysid], path) and keeps_on(here, heading_from(here, ahead), path)):
            continue
        if safety.check_plan(np.vstack([here, path]), zones, p.geofence):
            continue  # the leg from where it is now must be safe too
        req = ctl.request(lead, path, "tighten", zones, alerts)
        if req is not None:
            out.append(req)
    if out:
        ctl.plan_zones = zones
    return out
