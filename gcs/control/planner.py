"""The avoidance planner: paths for a swarm that keep out of danger discs and regroup.

Pure numpy, local frame (x east, y north, metres); no I/O, no clock. The control loop
takes each vehicle's slot at the target from ``gcs.control.slots``, calls ``plan``
whenever ``needs_replan`` says so, and ``path_threatened`` / ``path_length`` to judge.

How ``plan`` works
------------------
1. *Shortest way out.* A vehicle inside a zone first flies straight out of it (to
   ``clearance_m`` beyond its edge): radially, or where zones overlap along the shortest
   straight line out of them together.
2. *Sides.* Overlapping zones form a cluster; each vehicle passes a cluster on the side
   it is already on, so the swarm splits (``gcs.control.lanes``).
3. *Lanes.* On each side the threatened vehicles are ranked from the inside out and the
   k-th one keeps ``k * lane_m`` further out, so nested detours do not cross
   (``gcs.control.lanes``).
4. *Shortest path round the discs.* For one disc the optimum is tangent line, arc,
   tangent line. For several discs we search the tangent graph: nodes are the tangent
   points of the start, the goal and every disc (with the orientation the vehicle goes
   round it), edges are the common tangents that enter no disc and the arcs between
   tangent points on one disc that enter no other disc. Overlapping discs need no
   special case: tangent points inside another disc are never reachable and the arcs
   round the union are what is left. Dijkstra on exact lengths; no path with the side
   rule falls back to either side per disc; none at all is a ``PlanError``.
5. *Waypoints.* Each arc becomes a few vertices of the circumscribed polygon
   (``arc_step_deg`` at most between them), so every leg touches the planning circle
   at most at one point and is outside the zone by ``clearance_m`` (plus its lane)
   everywhere: paths have as few waypoints as that needs, and a vehicle whose straight
   line is clear gets ``[goal]``.

A goal inside a zone is a ``PlanError`` naming the vehicle and the zone (no path can end
there safely); the caller may move the goal with ``nearest_safe_point`` and plan again.
"""
from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np
from numpy.typing import ArrayLike, NDArray

from gcs.control.geometry import crossing_pairs, polyline_clearance, segment_point_distance, straight_exits, unit_directions
from gcs.control.lanes import MIN_STANDOFF_M, Scene, clusters, passing_sides, sides_and_lanes
from gcs.control.tangent_graph import route
from models.estimator.snapshot import JammerEstimate

Array = NDArray[np.float64]

# ``plan`` looks for crossing paths and untangles them for swarms up to this size,
# trying at most this many repairs.
UNTANGLE_MAX_N = 24
UNTANGLE_MAX_TRIES = 8
# A crossing is removed at up to this much more flight in total (m): the search once sent a
# vehicle 100 m round the far side of a zone to remove one of four crossings of a swarm that
# had bunched up (issue 14); a plan with a crossing left flies on, re-planned as it untangles.
# 25, not 50, since the vehicles fly in altitude layers (gcs.fleet.station ``alt_of``): two whose
# paths cross pass a layer apart, and at 50 m a crossing removed from an early, wide estimate sent
# the formation's front vehicle alone round the far side for the whole flight (docs/PATHS.md, ninth
# pass: sweeps 1.1046 -> 1.0873 and 1.1354 -> 1.1167, worst vehicle 1.47 -> 1.36 and 1.81 -> 1.39).
CROSSING_COST_M = 25.0


class PlanError(ValueError):
    """No safe plan exists (a goal inside a zone, a vehicle walled in, bad input)."""


@dataclass(frozen=True)
class Zone:
    """A danger disc: centre (m, local frame) and radius (m), margins included;
    ``spread_m``: how much of the radius is the estimate's uncertainty (it may shrink)."""

    x: float
    y: float
    radius_m: float
    spread_m: float = 0.0

    @property
    def centre(self) -> Array:
        return np.array([self.x, self.y], dtype=float)


def zone_from_estimate(
    jammer: JammerEstimate,
    base_margin_m: float = 5.0,
    sigma_k: float = 2.0,
    max_margin_m: float = 40.0,
    *,
    margin_m: float | None = None,
    sigma_margin: float | None = None,
) -> Zone:
    """The danger disc the planner keeps out of for one jammer estimate.

    ``radius = r_tau + base_margin_m + min(sigma_k * sqrt(pos_std^2 + r_tau_std^2), max_margin_m)``
    (all metres). The uncertainty term is capped at ``max_margin_m`` so that a
    barely-informed estimate (its prior std is kilometres) gives a wide but finite zone
    rather than one that swallows the target; whether such an estimate should be acted
    on at all is the caller's call (``Estimate.informative``, its position std).
    ``margin_m`` / ``sigma_margin`` are accepted as aliases of ``base_margin_m`` /
    ``sigma_k`` (the GCS config's names).
    """
    base = base_margin_m if margin_m is None else margin_m
    k = sigma_k if sigma_margin is None else sigma_margin
    vals = (jammer.x, jammer.y, jammer.r_tau_m, base, k)
    if not all(math.isfinite(v) for v in vals):
        raise ValueError(f"jammer estimate or margin is not finite: {vals}")
    spread = jammer.zone_std_m
    extra = min(k * spread, max_margin_m) if math.isfinite(spread) else max_margin_m
    radius = max(jammer.r_tau_m, 0.0) + max(base, 0.0) + max(extra, 0.0)
    return Zone(float(jammer.x), float(jammer.y), float(radius))


# ---- planning ------------------------------------------------------------------------
def plan(
    positions: ArrayLike,
    goals: ArrayLike,
    zones: list[Zone],
    comm_range_m: float = 20.0,
    *,
    clearance_m: float = 2.0,
    lane_m: float | None = None,
    arc_step_deg: float = 20.0,
    move_unsafe_goals: bool = False,
    ahead: list[Array | None] | None = None,
) -> list[Array]:
    """One path per vehicle: waypoints (M_i, 2), not including its position, ending at its goal.

    ``clearance_m``: every leg stays at least this far outside every zone (m); plan with
    ``clearance_m >= needs_replan``'s ``tolerance_m`` so that a zone moving less than the
    tolerance never threatens the plan. ``lane_m``: extra clearance per vehicle ranked
    further out on one side of a zone (m; default ``comm_range_m / 5``: neighbours keep
    apart but stay in range). ``arc_step_deg``: the most an arc is turned between two
    waypoints (a 20 deg step costs ~1 % over the exact arc). See the module docstring for
    the method. ``ahead``: per vehicle, its position then the path it flies now (or None);
    the side it goes round a zone on is kept (``gcs.control.lanes.passing_sides``).
    Raises ``PlanError`` for a goal inside a zone or a vehicle walled in;
    with ``move_unsafe_goals`` such a goal is replaced by ``nearest_safe_point`` instead
    (the path then ends there, not at the goal: the caller sees it in ``path[-1]``).
    """
    p = as_points(positions, "positions")
    g = as_points(goals, "goals")
    if g.shape != p.shape:
        raise PlanError(f"goals {g.shape} do not match positions {p.shape}")
    centres, radii = _zone_arrays(zones)
    if len(radii) == 0:
        return [gi.reshape(1, 2).copy() for gi in g]
    if move_unsafe_goals:
        g = np.array([nearest_safe_point(gi, zones, clearance_m) for gi in g])
    _check_goals(g, centres, radii)
    exits = [_way_out(pi, gi, centres, radii, clearance_m) for pi, gi in zip(p, g)]
    groups = clusters(centres, radii)
    scene = Scene(
        positions=p,
        starts=np.array([e[-1] if len(e) else pi for e, pi in zip(exits, p)]),
        goals=g,
        exits=exits,
        centres=centres,
        radii=radii,
        clusters=groups,
        clearance_m=clearance_m,
        lane_m=comm_range_m / 5.0 if lane_m is None else float(lane_m),
        step_rad=math.radians(arc_step_deg),
        keep=None if ahead is None else passing_sides(ahead, centres, radii, groups),
    )
    return _untangle(scene)


@dataclass
class _Choice:
    """Departures from the default sides and lane order, found by ``_untangle``."""

    flips: frozenset[tuple[int, int]] = frozenset()  # (vehicle, cluster): the other side
    swaps: frozenset[tuple[int, int, int]] = frozenset()  # (vehicle, vehicle, cluster): lanes swapped
    paths: list[Array] = field(default_factory=list)
    detours: dict[int, set[int]] = field(default_factory=dict)  # cluster -> vehicles pushed out by it
    crossings: list[tuple[int, int]] = field(default_factory=list)
    length_m: float = 0.0


def _untangle(scene: Scene) -> list[Array]:
    """Plan with the default sides and lanes; while two paths cross, try flipping one of
    the pair to the other side of a zone they share, or swapping their lanes (a local
    search of at most ``UNTANGLE_MAX_TRIES`` steps), and keep the best plan seen (fewest
    crossings, then shortest, a crossing weighing ``CROSSING_COST_M``). Swarms above ``UNTANGLE_MAX_N`` keep the default (the
    crossing test is quadratic in legs)."""
    memo: _Routes = {}
    best = cur = _solve(scene, _Choice(), memo)
    if len(scene.goals) > UNTANGLE_MAX_N:
        return best.paths
    seen = {(cur.flips, cur.swaps)}
    for _ in range(UNTANGLE_MAX_TRIES):
        if not best.crossings or not cur.crossings:
            break  # untangled, or the step taken has nothing left to repair (it cost more)
        tries = [c for c in _repairs(cur) if (c.flips, c.swaps) not in seen]
        if not tries:
            break
        seen |= {(c.flips, c.swaps) for c in tries}
        # the best neighbour, even if no better: a plateau step may lead to an untangling
        cur = min((_solve(scene, c, memo) for c in tries), key=_badness)
        if _badness(cur) < _badness(best):
            best = cur
    return best.paths


def _badness(c: _Choice) -> float:
    return c.length_m + CROSSING_COST_M * len(c.crossings)


def _repairs(c: _Choice) -> list[_Choice]:
    """For the first crossing pair: flip either to the other side of a cluster both go
    round, or swap their lanes there."""
    i, j = c.crossings[0]
    out = []
    for ci, pushed in c.detours.items():
        if i in pushed and j in pushed:
            out += [
                _Choice(c.flips ^ {(i, ci)}, c.swaps),
                _Choice(c.flips ^ {(j, ci)}, c.swaps),
                _Choice(c.flips, c.swaps ^ {(i, j, ci)}),
            ]
    return out


# One plan's routes, by vehicle and what its route depends on (its planned radii and sides):
# the untangling's neighbouring choices differ for one or two vehicles, so most of a
# choice's routes were already found for another (a two-zone plan took 0.1-0.2 s of CPU,
# two thirds of it in routes found again).
_Routes = dict[tuple[int, bytes, bytes], "list[Array] | None"]


def _solve(scene: Scene, choice: _Choice, memo: _Routes | None = None) -> _Choice:
    """Paths for one choice of sides and lanes, with their crossings and total length."""
    memo = {} if memo is None else memo
    orient, plan_r, detours = sides_and_lanes(scene, choice.flips, choice.swaps)
    straight = np.all(segment_point_distance(scene.starts, scene.goals, scene.centres) >= plan_r, axis=1)
    paths = []
    for i, (s, g) in enumerate(zip(scene.starts, scene.goals)):
        key = (i, plan_r[i].tobytes(), orient[i].tobytes())
        if straight[i]:
            mid: list[Array] | None = []
        elif key in memo:
            mid = memo[key]
        else:
            mid = memo[key] = route(s, g, scene.centres, plan_r[i], orient[i], scene.step_rad)
        if mid is None:
            raise PlanError(f"vehicle {i}: no safe path from ({s[0]:.1f}, {s[1]:.1f}) to ({g[0]:.1f}, {g[1]:.1f})")
        paths.append(np.array([*scene.exits[i], *mid, g], dtype=float).reshape(-1, 2))
    polys = [np.vstack([s, pth]) for s, pth in zip(scene.positions, paths)] if len(paths) <= UNTANGLE_MAX_N else []
    choice.paths, choice.detours = paths, detours
    if len(paths) <= UNTANGLE_MAX_N:  # only the untangling search needs these
        choice.crossings = crossing_pairs(polys)
        choice.length_m = sum(path_length(s, pth) for s, pth in zip(scene.positions, paths))
    return choice


def as_points(a: ArrayLike, name: str) -> Array:
    """``a`` as an (N, 2) array of finite metres (one point may come as (2,)); else a ``PlanError`` naming it."""
    arr = np.asarray(a, dtype=float)
    if arr.ndim == 1 and arr.shape == (2,):
        arr = arr[None, :]
    if arr.ndim != 2 or arr.shape[1] != 2:
        raise PlanError(f"{name}: expected an (N, 2) array of metres, got shape {arr.shape}")
    if not np.all(np.isfinite(arr)):
        raise PlanError(f"{name}: not finite at row {int(np.argmin(np.all(np.isfinite(arr), axis=1)))}")
    return arr


def _zone_arrays(zones: list[Zone]) -> tuple[Array, Array]:
    centres = np.array([[z.x, z.y] for z in zones], dtype=float).reshape(-1, 2)
    radii = np.array([z.radius_m for z in zones], dtype=float).reshape(-1)
    bad = ~np.isfinite(radii) | (radii < 0) | ~np.all(np.isfinite(centres), axis=1)
    if np.any(bad):
        raise PlanError(f"zone {int(np.argmax(bad))} is not a finite disc: {zones[int(np.argmax(bad))]}")
    return centres, radii


def _check_goals(g: Array, centres: Array, radii: Array) -> None:
    d = np.linalg.norm(g[:, None, :] - centres[None, :, :], axis=-1)
    inside = np.argwhere(d <= radii[None, :])
    if len(inside):
        i, z = (int(v) for v in inside[0])
        raise PlanError(
            f"vehicle {i}: goal ({g[i, 0]:.1f}, {g[i, 1]:.1f}) is inside zone {z} "
            f"(centre ({centres[z, 0]:.1f}, {centres[z, 1]:.1f}), radius {radii[z]:.1f} m)"
        )


def _way_out(p: Array, goal: Array, centres: Array, radii: Array, clearance_m: float) -> list[Array]:
    """The way out (one waypoint, ``clearance_m`` outside every zone) for ``p`` inside a zone
    (none when it is outside all): the shortest straight line out of the zones together,
    over the radial directions of the zones it is in, the goal's and 72 round the circle.
    Radially out of one zone alone; where zones overlap, a radial exit out of one may end
    deep in the next (sweep seed 2: a vehicle 5 m from a second zone's centre had no
    mission that passed the checks and flew on into the jammer), so the zones are left
    together, in a straight line."""
    rel = p - centres
    d = np.linalg.norm(rel, axis=1)
    inside = d < radii
    if not inside.any():
        return []
    towards = [rel[i] / d[i] for i in np.flatnonzero(inside) if d[i] > 1e-9]
    if np.linalg.norm(goal - p) > 1e-9:
        towards.append((goal - p) / np.linalg.norm(goal - p))
    dirs = np.vstack(towards + [unit_directions()])
    t = straight_exits(p, centres, radii + clearance_m + MIN_STANDOFF_M, dirs)
    best = int(np.argmin(t))
    return [p + dirs[best] * (float(t[best]) + 1e-6)]


# ---- judging plans -------------------------------------------------------------------
def path_threatened(start: ArrayLike, path: ArrayLike, zones: list[Zone]) -> bool:
    """Does any leg from ``start`` through every waypoint of ``path`` enter a zone?"""
    if not zones:
        return False
    pts = np.vstack([np.asarray(start, dtype=float).reshape(1, 2), np.asarray(path, dtype=float).reshape(-1, 2)])
    centres, radii = _zone_arrays(zones)
    return polyline_clearance(pts, centres, radii) < 0


def path_length(start: ArrayLike, path: ArrayLike) -> float:
    """Length (m) of the polyline from ``start`` through every waypoint of ``path``."""
    pts = np.vstack([np.asarray(start, dtype=float).reshape(1, 2), np.asarray(path, dtype=float).reshape(-1, 2)])
    return float(np.sum(np.linalg.norm(np.diff(pts, axis=0), axis=1)))


def needs_replan(
    start: ArrayLike, path: ArrayLike, old_zones: list[Zone], new_zones: list[Zone], tolerance_m: float = 2.0
) -> bool:
    """Should the path planned against ``old_zones`` be planned again now that ``new_zones`` are known?

    Yes when a new zone threatens it (``path_threatened``). Otherwise the hysteresis: a
    zone that moved and changed radius by less than ``tolerance_m`` in total
    (``|d centre| + |d radius|``, m) does not count, however often it jitters, because
    ``old_zones`` must be the zones the path was *planned* for, not the last tick's: a
    slow drift adds up until it passes the tolerance, and then re-plans once. A zone
    that changed more re-plans (the detour may now be needlessly wide); a new zone
    that does not threaten the path does not; a zone that vanished re-plans only if the
    path came within one radius of its edge (the detour was for it). Plan with
    ``clearance_m >= tolerance_m`` so a change below the tolerance can never threaten.
    """
    if path_threatened(start, path, new_zones):
        return True
    pts = np.vstack([np.asarray(start, dtype=float).reshape(1, 2), np.asarray(path, dtype=float).reshape(-1, 2)])
    unmatched = list(range(len(old_zones)))
    for z in new_zones:
        if not unmatched:
            break
        j = min(unmatched, key=lambda k: math.hypot(old_zones[k].x - z.x, old_zones[k].y - z.y))
        old = old_zones[j]
        if math.hypot(old.x - z.x, old.y - z.y) + abs(old.radius_m - z.radius_m) > tolerance_m:
            return True
        unmatched.remove(j)
    for j in unmatched:
        old = old_zones[j]
        if polyline_clearance(pts, old.centre[None, :], [old.radius_m]) < old.radius_m:
            return True
    return False


def nearest_safe_point(point: ArrayLike, zones: list[Zone], clearance_m: float = 2.0) -> Array:
    """``point`` itself if it is outside every zone, else the nearest point ``clearance_m``
    outside the zones (``_way_out``: straight out of them together). For a goal inside a zone."""
    p = np.asarray(point, dtype=float).reshape(2)
    if not zones:
        return p.copy()
    centres, radii = _zone_arrays(zones)
    out = _way_out(p, p, centres, radii, clearance_m)
    return out[-1] if out else p.copy()
