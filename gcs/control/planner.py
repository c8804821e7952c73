"""The avoidance planner: paths for a swarm that keep out of danger discs and regroup.

Pure numpy, local frame (x east, y north, metres); no I/O, no clock. The control loop
calls ``assign_slots`` once (which slot at the target each vehicle takes), ``plan``
whenever ``needs_replan`` says so, and ``path_threatened`` / ``path_length`` to judge.

How ``plan`` works
------------------
1. *Shortest way out.* A vehicle inside a zone first flies radially out of it (to
   ``clearance_m`` beyond its edge); overlapping zones are left one after another.
2. *Sides.* Overlapping zones form a cluster. For each cluster a vehicle passes on the
   side it is already on: if the cluster's centre lies left of its straight line to the
   goal it keeps the cluster on its left (goes round it counter-clockwise, i.e. passes
   right), and the other way round. Vehicles left of the line through the zone centre
   along the travel direction therefore go left, the others right: the swarm splits.
3. *Lanes.* On each side the threatened vehicles are ranked from the inside out (by how
   far their straight path misses the centre; a leading vehicle counts as slightly
   further in), and the k-th one keeps ``k * lane_m`` further out. Nested detours do not
   cross, which the shared shortest path round one disc would (every vehicle would
   hug the same arc).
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

from gcs.control.assignment import min_cost_assignment, order_assignment
from gcs.control.geometry import crossing_pairs, polyline_clearance, segment_point_distance
from gcs.control.tangent_graph import route
from models.estimator.snapshot import JammerEstimate

Array = NDArray[np.float64]

# Distances kept between a start/goal and its planning circle (m), so tangents exist.
MIN_STANDOFF_M = 0.1
HUNGARIAN_MAX_N = 300
# ``plan`` looks for crossing paths and untangles them for swarms up to this size,
# trying at most this many repairs.
UNTANGLE_MAX_N = 24
UNTANGLE_MAX_TRIES = 8


class PlanError(ValueError):
    """No safe plan exists (a goal inside a zone, a vehicle walled in, bad input)."""


@dataclass(frozen=True)
class Zone:
    """A danger disc: centre (m, local frame) and radius (m), margins included."""

    x: float
    y: float
    radius_m: float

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
    spread = math.hypot(jammer.pos_std_m, jammer.r_tau_std_m)
    extra = min(k * spread, max_margin_m) if math.isfinite(spread) else max_margin_m
    radius = max(jammer.r_tau_m, 0.0) + max(base, 0.0) + max(extra, 0.0)
    return Zone(float(jammer.x), float(jammer.y), float(radius))


# ---- slots ---------------------------------------------------------------------------
def assign_slots(positions: ArrayLike, target_center: ArrayLike, slots: ArrayLike) -> NDArray[np.int64]:
    """Which slot each vehicle takes: ``perm[i]`` is vehicle i's row of ``slots``.

    ``slots`` (N, 2) are absolute positions at the target, or offsets from
    ``target_center`` (taken as offsets when their centroid is nearer the origin than
    the target). The assignment minimises the total straight-line distance (Hungarian
    algorithm, N <= 300); such an assignment never has two straight paths crossing
    (uncrossing two would shorten the sum), so the swarm keeps its lateral order; of
    equal sums the one with the most even distances wins (a translated formation maps
    onto itself).
    Larger swarms are matched by their order across and along the travel direction.
    """
    p = _as_points(positions, "positions")
    s = _as_points(slots, "slots")
    t = np.asarray(target_center, dtype=float).reshape(2)
    if s.shape != p.shape:
        raise ValueError(f"slots {s.shape} do not match positions {p.shape}")
    if np.linalg.norm(s.mean(axis=0)) < np.linalg.norm(s.mean(axis=0) - t):
        s = s + t
    if len(p) <= HUNGARIAN_MAX_N:
        d = np.linalg.norm(p[:, None, :] - s[None, :, :], axis=-1)
        # Ties (vehicles in file behind one another) go to the most even distances, i.e.
        # a translated formation keeps its shape and a follower never flies through the
        # slot where its leader stops. The term moves the sum by < 1e-7 of the longest leg.
        return min_cost_assignment(d + 1e-7 * d * d / max(float(d.max()), 1e-9))
    return order_assignment(p, s)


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
) -> list[Array]:
    """One path per vehicle: waypoints (M_i, 2), not including its position, ending at its goal.

    ``clearance_m``: every leg stays at least this far outside every zone (m); plan with
    ``clearance_m >= needs_replan``'s ``tolerance_m`` so that a zone moving less than the
    tolerance never threatens the plan. ``lane_m``: extra clearance per vehicle ranked
    further out on one side of a zone (m; default ``comm_range_m / 5``: neighbours keep
    apart but stay in range). ``arc_step_deg``: the most an arc is turned between two
    waypoints (a 20 deg step costs ~1 % over the exact arc). See the module docstring for
    the method. Raises ``PlanError`` for a goal inside a zone or a vehicle walled in;
    with ``move_unsafe_goals`` such a goal is replaced by ``nearest_safe_point`` instead
    (the path then ends there, not at the goal: the caller sees it in ``path[-1]``).
    """
    p = _as_points(positions, "positions")
    g = _as_points(goals, "goals")
    if g.shape != p.shape:
        raise PlanError(f"goals {g.shape} do not match positions {p.shape}")
    centres, radii = _zone_arrays(zones)
    if len(radii) == 0:
        return [gi.reshape(1, 2).copy() for gi in g]
    if move_unsafe_goals:
        g = np.array([nearest_safe_point(gi, zones, clearance_m) for gi in g])
    _check_goals(g, centres, radii)
    exits = [_way_out(pi, gi, centres, radii, clearance_m) for pi, gi in zip(p, g)]
    scene = _Scene(
        positions=p,
        starts=np.array([e[-1] if len(e) else pi for e, pi in zip(exits, p)]),
        goals=g,
        exits=exits,
        centres=centres,
        radii=radii,
        clusters=_clusters(centres, radii),
        clearance_m=clearance_m,
        lane_m=comm_range_m / 5.0 if lane_m is None else float(lane_m),
        step_rad=math.radians(arc_step_deg),
    )
    return _untangle(scene)


@dataclass
class _Scene:
    """Everything ``plan`` fixed before choosing sides and lanes."""

    positions: Array
    starts: Array  # where the search starts: the position, or the last exit point
    goals: Array
    exits: list[list[Array]]
    centres: Array
    radii: Array
    clusters: list[list[int]]
    clearance_m: float
    lane_m: float
    step_rad: float


@dataclass
class _Choice:
    """Departures from the default sides and lane order, found by ``_untangle``."""

    flips: frozenset[tuple[int, int]] = frozenset()  # (vehicle, cluster): the other side
    swaps: frozenset[tuple[int, int, int]] = frozenset()  # (vehicle, vehicle, cluster): lanes swapped
    paths: list[Array] = field(default_factory=list)
    detours: dict[int, set[int]] = field(default_factory=dict)  # cluster -> vehicles pushed out by it
    crossings: list[tuple[int, int]] = field(default_factory=list)
    length_m: float = 0.0


def _untangle(scene: _Scene) -> list[Array]:
    """Plan with the default sides and lanes; while two paths cross, try flipping one of
    the pair to the other side of a zone they share, or swapping their lanes (a local
    search of at most ``UNTANGLE_MAX_TRIES`` steps), and keep the best plan seen (fewest
    crossings, then shortest). Swarms above ``UNTANGLE_MAX_N`` keep the default (the
    crossing test is quadratic in legs)."""
    best = cur = _solve(scene, _Choice())
    if len(scene.goals) > UNTANGLE_MAX_N:
        return best.paths
    seen = {(cur.flips, cur.swaps)}
    for _ in range(UNTANGLE_MAX_TRIES):
        if not best.crossings:
            break
        tries = [c for c in _repairs(cur) if (c.flips, c.swaps) not in seen]
        if not tries:
            break
        seen |= {(c.flips, c.swaps) for c in tries}
        # the best neighbour, even if no better: a plateau step may lead to an untangling
        cur = min((_solve(scene, c) for c in tries), key=_badness)
        if _badness(cur) < _badness(best):
            best = cur
    return best.paths


def _badness(c: _Choice) -> tuple[int, float]:
    return len(c.crossings), c.length_m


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


def _solve(scene: _Scene, choice: _Choice) -> _Choice:
    """Paths for one choice of sides and lanes, with their crossings and total length."""
    orient, plan_r, detours = _sides_and_lanes(scene, choice)
    straight = np.all(segment_point_distance(scene.starts, scene.goals, scene.centres) >= plan_r, axis=1)
    paths = []
    for i, (s, g) in enumerate(zip(scene.starts, scene.goals)):
        mid = [] if straight[i] else route(s, g, scene.centres, plan_r[i], orient[i], scene.step_rad)
        if mid is None:
            raise PlanError(f"vehicle {i}: no safe path from ({s[0]:.1f}, {s[1]:.1f}) to ({g[0]:.1f}, {g[1]:.1f})")
        paths.append(np.array([*scene.exits[i], *mid, g], dtype=float).reshape(-1, 2))
    polys = [np.vstack([s, pth]) for s, pth in zip(scene.positions, paths)] if len(paths) <= UNTANGLE_MAX_N else []
    choice.paths, choice.detours = paths, detours
    if len(paths) <= UNTANGLE_MAX_N:  # only the untangling search needs these
        choice.crossings = crossing_pairs(polys)
        choice.length_m = sum(path_length(s, pth) for s, pth in zip(scene.positions, paths))
    return choice


def _as_points(a: ArrayLike, name: str) -> Array:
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
    """Radial exits (m) out of every zone ``p`` is inside, one after another."""
    out: list[Array] = []
    cur = p
    for _ in range(len(radii) + 1):
        d = np.linalg.norm(centres - cur, axis=1)
        inside = np.flatnonzero(d < radii)
        if len(inside) == 0:
            return out
        z = int(inside[np.argmin(radii[inside] - d[inside])])  # the nearest edge
        away = cur - centres[z]
        if np.linalg.norm(away) < 1e-9:
            away = goal - cur if np.linalg.norm(goal - cur) > 1e-9 else np.array([1.0, 0.0])
        cur = centres[z] + away / np.linalg.norm(away) * (radii[z] + clearance_m + MIN_STANDOFF_M)
        out.append(cur)
    raise PlanError(f"no way out of the zones from ({p[0]:.1f}, {p[1]:.1f})")


def _clusters(centres: Array, radii: Array) -> list[list[int]]:
    """Zones that overlap (transitively) form one cluster."""
    parent = list(range(len(radii)))

    def root(a: int) -> int:
        while parent[a] != a:
            parent[a] = parent[parent[a]]
            a = parent[a]
        return a

    for a in range(len(radii)):
        for b in range(a + 1, len(radii)):
            if np.linalg.norm(centres[a] - centres[b]) < radii[a] + radii[b]:
                parent[root(a)] = root(b)
    groups: dict[int, list[int]] = {}
    for a in range(len(radii)):
        groups.setdefault(root(a), []).append(a)
    return list(groups.values())


def _sides_and_lanes(scene: _Scene, choice: _Choice) -> tuple[NDArray[np.int64], Array, dict[int, set[int]]]:
    """Per vehicle and zone: the orientation to go round it (+1 ccw) and the planning
    radius (m); and per cluster the vehicles whose straight path it pushes out."""
    s, g, centres, radii = scene.starts, scene.goals, scene.centres, scene.radii
    orient = np.ones((len(s), len(radii)), dtype=np.int64)
    plan_r = np.tile(radii + scene.clearance_m, (len(s), 1))
    seg = g - s
    length = np.linalg.norm(seg, axis=1)
    u = seg / np.where(length > 0, length, 1.0)[:, None]
    line_d = segment_point_distance(s, g, centres)  # (n, nz): how close each straight path comes
    detours: dict[int, set[int]] = {}
    for ci, cl in enumerate(scene.clusters):
        ref = np.average(centres[cl], axis=0, weights=radii[cl] + 1e-9)
        rel = ref - s
        miss = u[:, 0] * rel[:, 1] - u[:, 1] * rel[:, 0]  # > 0: centre on the left
        along = -np.einsum("nd,nd->n", u, rel)  # ahead of the others: larger
        side = np.where(miss >= 0, 1, -1)
        ahead_g = -np.einsum("nd,nd->n", u, ref - g)
        _split_files(side, miss, along, ahead_g, np.any(line_d[:, cl] < radii[cl] + scene.clearance_m, axis=1), scene.lane_m)
        for i, cj in choice.flips:
            if cj == ci:
                side[i] = -side[i]
        orient[:, cl] = side[:, None]
        pushed: set[int] = set()
        for sgn in (1, -1):
            lanes = _lane_groups(np.flatnonzero(side == sgn), sgn * miss, along, scene.lane_m)
            _apply_swaps(lanes, [(i, j) for i, j, cj in choice.swaps if cj == ci])
            rank = 0
            for group in lanes:
                r_lane = radii[cl] + scene.clearance_m + rank * scene.lane_m
                plan_r[np.ix_(group, cl)] = r_lane
                hit = [int(i) for i in group if np.any(line_d[i, cl] < r_lane)]
                pushed.update(hit)
                rank += 1 if hit else 0
        detours[ci] = pushed
    _standoff(plan_r, s, g, centres, radii, scene.clearance_m)
    return orient, plan_r, detours


def _lane_groups(members: NDArray[np.int64], depth: Array, along: Array, lane_m: float) -> list[list[int]]:
    """Vehicles of one side, inside out, grouped into lanes.

    ``depth``: how far each straight path passes from the centre on this side (m; a
    vehicle sent to the far side of the centre line has a negative one and goes
    innermost). Vehicles within half a lane of each other are one file: a file of one or
    two gets a lane each (the leader inside), a longer file shares one lane, the
    followers flying in the leader's wake (their paths touch where they join it).
    """
    order = [int(i) for i in members[np.argsort(depth[members], kind="stable")]]
    files: list[list[int]] = []
    for i in order:
        if files and depth[i] - depth[files[-1][-1]] < lane_m / 2:
            files[-1].append(i)
        else:
            files.append([i])
    lanes: list[list[int]] = []
    for f in files:
        f.sort(key=lambda i: -along[i])
        lanes += [[i] for i in f] if len(f) <= 2 else [f]
    return lanes


def _apply_swaps(lanes: list[list[int]], swaps: list[tuple[int, int]]) -> None:
    """Exchange the lanes of each pair (in place)."""
    for i, j in swaps:
        where = {v: (k, m) for k, group in enumerate(lanes) for m, v in enumerate(group)}
        if i in where and j in where:
            (ki, mi), (kj, mj) = where[i], where[j]
            lanes[ki][mi], lanes[kj][mj] = j, i


def _split_files(side: NDArray[np.int64], miss: Array, ahead_s: Array, ahead_g: Array, pushed: NDArray[np.bool_], lane_m: float) -> None:
    """Send the follower of a pair in file to the other side (in place).

    Two vehicles in file (straight paths less than half a lane apart) whose starts and
    goals come in the same order along the track cannot both go round one side in
    nested lanes without crossing: the leader must take the inner lane to get in and the
    outer one to get out. So the follower goes round the other side. Longer files (big
    swarms) stay together and share one lane, the followers flying in the leader's wake.
    """
    for sgn in (1, -1):
        members = np.flatnonzero((side == sgn) & pushed)
        if len(members) < 2:
            continue
        depth = np.abs(miss[members])
        mates = members[depth - depth.min() < lane_m / 2]
        if len(mates) != 2:
            continue  # not a pair, or longer files: they fly in file, sharing a lane
        a, b = mates
        if (ahead_s[a] - ahead_s[b]) * (ahead_g[a] - ahead_g[b]) > 0:
            # the one nearer the centre line crosses it (the follower on a tie)
            da, db = abs(miss[a]), abs(miss[b])
            nearer = a if (da, ahead_s[b]) < (db, ahead_s[a]) else b
            side[nearer] = -sgn


def _standoff(plan_r: Array, s: Array, g: Array, centres: Array, radii: Array, clearance_m: float) -> None:
    """Shrink planning radii (in place) that would hold a start or goal inside."""
    ds = np.linalg.norm(s[:, None, :] - centres[None, :, :], axis=-1)
    dg = np.linalg.norm(g[:, None, :] - centres[None, :, :], axis=-1)
    near = np.minimum(ds, dg)
    floor = radii[None, :] + np.minimum(clearance_m, 0.5 * (near - radii[None, :]))
    plan_r[:] = np.maximum(np.minimum(plan_r, near - MIN_STANDOFF_M), floor)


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
    outside the zones (radially out, zone after zone). For a goal inside a zone."""
    p = np.asarray(point, dtype=float).reshape(2)
    if not zones:
        return p.copy()
    centres, radii = _zone_arrays(zones)
    out = _way_out(p, p, centres, radii, clearance_m)
    return out[-1] if out else p.copy()
