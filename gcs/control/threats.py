"""Which vehicles' paths the danger zones threaten, and the safe way out when no plan passes.

Pure numpy (no state): the controller (``gcs.control.controller``) asks ``threatened``
each tick for every vehicle still flying, with the part of its path still ahead, and
falls back on ``safe_fallback`` for a vehicle whose own mission runs into a zone when
the new plan for it fails the safety checks (issue 6). ``same_path`` is its hysteresis:
a re-planned path this close to the old one is not re-uploaded.
"""
from __future__ import annotations

import math
from collections.abc import Sequence
from typing import Any

import numpy as np
from numpy.typing import NDArray

from gcs.control import safety
from gcs.control.geometry import segment_point_distance
from gcs.control.planner import PlanError, nearest_safe_point

Array = NDArray[np.float64]
# A re-planned path that stays within this of the old one everywhere is not re-uploaded (m).
SAME_PATH_TOL_M = 2.0


def threatened(here: Sequence[tuple[float, float]], ahead: Sequence[Array | None], zones: list[Any],
               horizon_m: float = math.inf, reaction_m: float = 0.0) -> list[bool]:
    """Per vehicle (at ``here``, m, with the path ``ahead`` of it): does that path enter a
    zone within ``horizon_m`` of flying, less the zone's uncertain part (``spread_m``: the
    edge of a wide zone is where the jammer might be, not where it is) but never less than
    ``reaction_m``? Vectorised over every leg of every vehicle.

    The horizon is why a swarm that knows little flies straight on: a far zone that lies
    across the path is not acted on until the vehicle is within the horizon of it, by when
    the estimate (made from closer, stronger measurements) has shrunk and moved to where
    the jammer is; acting on the early, wide zone would set a long detour round a disc
    that is mostly not there."""
    if not zones or not here:
        return [False] * len(here)
    if math.isfinite(horizon_m):  # per zone: its uncertain part shortens its horizon
        out = [False] * len(here)
        for z in zones:
            h = max(horizon_m - float(getattr(z, "spread_m", 0.0)), reaction_m)
            clipped = [r if r is None or math.dist(xy, (z.x, z.y)) < z.radius_m  # inside: its whole way out
                       else clip_path(np.vstack([xy, r]), h)[1:] for xy, r in zip(here, ahead)]
            out = [o or t for o, t in zip(out, threatened(here, clipped, [z]))]
        return out
    a, b, owner = [], [], []
    for i, (xy, rest) in enumerate(zip(here, ahead)):
        if rest is None or not len(rest):
            continue
        pts = np.vstack([xy, rest])
        a.append(pts[:-1])
        b.append(pts[1:])
        owner += [i] * (len(pts) - 1)
    if not owner:
        return [False] * len(here)
    centres = np.array([[z.x, z.y] for z in zones])
    radii = np.array([z.radius_m for z in zones])
    a_, b_ = np.vstack(a), np.vstack(b)
    dist = segment_point_distance(a_, b_, centres)  # (legs, zones)
    bad = np.any((dist < radii[None, :]) & ~_leads_out(a_, b_, centres, radii, np.asarray(owner)), axis=1)
    out = [False] * len(here)
    for i in np.asarray(owner)[bad]:
        out[int(i)] = True
    return out


def clip_path(pts: Array, length_m: float) -> Array:
    """The first ``length_m`` of the polyline ``pts`` (K >= 1 points, m)."""
    if not math.isfinite(length_m) or len(pts) < 2:
        return pts
    legs = np.linalg.norm(np.diff(pts, axis=0), axis=1)
    ends = np.cumsum(legs)
    k = int(np.searchsorted(ends, length_m))
    if k >= len(legs):
        return pts
    before = ends[k] - legs[k]
    t = (length_m - before) / legs[k] if legs[k] > 0 else 0.0
    return np.vstack([pts[: k + 1], pts[k] + t * (pts[k + 1] - pts[k])])


def safe_fallback(sysid: int, here: tuple[float, float], zones: list[Any], pad_m: float, geofence: Any,
                  alerts: list[str], why: str = "its new plan failed the checks") -> tuple[Array | None, str]:
    """Instead of a mission into a zone (no safe plan: ``why``), hold at the first of these
    that passes the checks: straight out of the zone it is deepest in (``pad_m`` past its
    edge), the nearest safe point (out of every zone in turn: the first exit may end in a
    neighbour), or a stop where it is. The alert says why and where it holds."""
    xy = np.array(here, dtype=float)
    depth = [(z.radius_m - math.dist(here, (z.x, z.y)), z) for z in zones]
    inside = max((dz for dz in depth if dz[0] > 0), key=lambda dz: dz[0], default=None)
    candidates = [xy]
    if inside is not None:
        z = inside[1]
        away = xy - np.array([z.x, z.y])
        n = float(np.linalg.norm(away))
        unit = away / n if n > 1e-6 else np.array([-1.0, 0.0])
        candidates = [np.array([z.x, z.y]) + unit * (z.radius_m + pad_m), _nearest_safe(xy, zones, pad_m)]
    problems: list[str] = []
    for point in candidates:
        if point is None:
            continue
        problems = safety.check_plan(np.vstack([xy, point]), zones, geofence)
        if not problems:
            alerts.append(f"sysid {sysid}: no safe plan ({why}): held at the nearest safe point "
                          f"({point[0]:.1f}, {point[1]:.1f}) instead")
            return point.reshape(1, 2), "safe-stop"
    alerts.append(f"plan for sysid {sysid} not sent: no safe plan ({why}) and no safe point to hold at either: "
                  f"{'; '.join(problems)}")
    return None, "safe-stop"


def _nearest_safe(xy: Array, zones: list[Any], pad_m: float) -> Array | None:
    """``planner.nearest_safe_point``, or None when the zones wall it in."""
    try:
        return nearest_safe_point(xy, zones, pad_m)
    except PlanError:
        return None


def same_path(a: Array, b: Array) -> bool:
    """Same number of waypoints, each within ``SAME_PATH_TOL_M``."""
    return a.shape == b.shape and bool(np.all(np.linalg.norm(a - b, axis=1) <= SAME_PATH_TOL_M))


def _leads_out(a: Array, b: Array, centres: Array, radii: Array, owner: NDArray[np.int64]) -> NDArray[np.bool_]:
    """(legs, zones): a vehicle's first leg that starts inside a zone and leads straight out
    of it (the planner's way out) is no threat from that zone."""
    first = np.r_[True, owner[1:] != owner[:-1]]
    da = np.linalg.norm(a[:, None, :] - centres[None], axis=-1)
    db = np.linalg.norm(b[:, None, :] - centres[None], axis=-1)
    outward = np.einsum("ld,lzd->lz", b - a, a[:, None, :] - centres[None]) >= 0.0
    return first[:, None] & (da < radii[None]) & (db >= radii[None]) & outward
