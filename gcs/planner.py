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

import heapq
import math
from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike, NDArray

from gcs.geometry import arc_vertices, polyline_clearance, segment_point_distance, sweep, tangent
from models.snapshot import JammerEstimate

Array = NDArray[np.float64]

# A leading vehicle (1 m further along its track) ranks as this much closer to the zone
# when lanes are handed out: of two vehicles with the same miss distance the one ahead
# takes the inner lane, so the one behind never has to cut across it.
ALONG_TRACK_WEIGHT = 0.05
# Legs are accepted when they come no closer than this fraction of a radius inside a
# planning circle: tangent legs touch it by construction (round-off only).
TOUCH_TOL = 1e-7
# Distances kept between a start/goal and its planning circle (m), so tangents exist.
MIN_STANDOFF_M = 0.1
HUNGARIAN_MAX_N = 300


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
    (uncrossing two would shorten the sum), so the swarm keeps its lateral order.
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
        cost = np.linalg.norm(p[:, None, :] - s[None, :, :], axis=-1)
        return _hungarian(cost)
    return _order_match(p, s)


def _order_match(p: Array, s: Array) -> NDArray[np.int64]:
    u = s.mean(axis=0) - p.mean(axis=0)
    u = u / (np.linalg.norm(u) or 1.0)
    n = np.array([-u[1], u[0]])

    def order(q: Array) -> NDArray[np.int64]:
        rel = q - q.mean(axis=0)
        return np.lexsort((np.round(rel @ u, 6), np.round(rel @ n, 6)))

    perm = np.empty(len(p), dtype=np.int64)
    perm[order(p)] = order(s)
    return perm


def _hungarian(cost: Array) -> NDArray[np.int64]:
    """Min-cost perfect matching of a square cost matrix (shortest augmenting paths)."""
    n = cost.shape[0]
    u = np.zeros(n + 1)
    v = np.zeros(n + 1)
    match = np.zeros(n + 1, dtype=np.int64)  # match[j]: row (1-based) holding column j
    for i in range(1, n + 1):
        match[0] = i
        j0 = 0
        minv = np.full(n + 1, np.inf)
        way = np.zeros(n + 1, dtype=np.int64)
        used = np.zeros(n + 1, dtype=bool)
        while match[j0] != 0:
            used[j0] = True
            i0 = match[j0]
            free = ~used[1:]
            cur = cost[i0 - 1] - u[i0] - v[1:]
            better = free & (cur < minv[1:])
            minv[1:][better] = cur[better]
            way[1:][better] = j0
            cand = np.where(free, minv[1:], np.inf)
            j1 = int(np.argmin(cand)) + 1
            delta = cand[j1 - 1]
            u[match[used]] += delta
            v[used] -= delta
            minv[1:][free] -= delta
            j0 = j1
        while j0:
            j1 = way[j0]
            match[j0] = match[j1]
            j0 = j1
    perm = np.empty(n, dtype=np.int64)
    perm[match[1:] - 1] = np.arange(n)
    return perm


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
) -> list[Array]:
    """One path per vehicle: waypoints (M_i, 2), not including its position, ending at its goal.

    ``clearance_m``: every leg stays at least this far outside every zone (m); plan with
    ``clearance_m >= needs_replan``'s ``tolerance_m`` so that a zone moving less than the
    tolerance never threatens the plan. ``lane_m``: extra clearance per vehicle ranked
    further out on one side of a zone (m; default ``comm_range_m / 5``: neighbours keep
    apart but stay in range). ``arc_step_deg``: the most an arc is turned between two
    waypoints (a 20 deg step costs ~1 % over the exact arc). See the module docstring for
    the method. Raises ``PlanError`` for a goal inside a zone or a vehicle walled in.
    """
    p = _as_points(positions, "positions")
    g = _as_points(goals, "goals")
    if g.shape != p.shape:
        raise PlanError(f"goals {g.shape} do not match positions {p.shape}")
    centres, radii = _zone_arrays(zones)
    if len(radii) == 0:
        return [gi.reshape(1, 2).copy() for gi in g]
    _check_goals(g, centres, radii)
    lane = comm_range_m / 5.0 if lane_m is None else float(lane_m)
    exits = [_way_out(pi, gi, centres, radii, clearance_m) for pi, gi in zip(p, g)]
    starts = np.array([e[-1] if len(e) else pi for e, pi in zip(exits, p)])
    orient, plan_r = _sides_and_lanes(starts, g, centres, radii, clearance_m, lane)
    step = math.radians(arc_step_deg)
    paths = []
    for i in range(len(p)):
        mid = _route(starts[i], g[i], centres, plan_r[i], orient[i], step, i)
        pts = [*exits[i], *mid, g[i]]
        paths.append(np.array(pts, dtype=float).reshape(-1, 2))
    return paths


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


def _sides_and_lanes(
    s: Array, g: Array, centres: Array, radii: Array, clearance_m: float, lane_m: float
) -> tuple[NDArray[np.int64], Array]:
    """Per vehicle and zone: the orientation to go round it (+1 ccw) and the planning radius (m)."""
    n, nz = len(s), len(radii)
    orient = np.ones((n, nz), dtype=np.int64)
    plan_r = np.tile(radii + clearance_m, (n, 1))
    seg = g - s
    length = np.linalg.norm(seg, axis=1)
    u = seg / np.where(length > 0, length, 1.0)[:, None]
    line_d = segment_point_distance(s, g, centres)  # (n, nz): how close each straight path comes
    for cl in _clusters(centres, radii):
        ref = np.average(centres[cl], axis=0, weights=radii[cl] + 1e-9)
        rel = ref - s
        miss = u[:, 0] * rel[:, 1] - u[:, 1] * rel[:, 0]  # > 0: centre on the left
        along = -np.einsum("nd,nd->n", u, rel)  # ahead of the others: larger
        side = np.where(miss >= 0, 1, -1)
        orient[:, cl] = side[:, None]
        for sgn in (1, -1):
            members = np.flatnonzero(side == sgn)
            key = np.abs(miss[members]) - ALONG_TRACK_WEIGHT * along[members]
            rank = 0
            for i in members[np.argsort(key, kind="stable")]:
                r_lane = radii[cl] + clearance_m + rank * lane_m
                plan_r[i, cl] = r_lane
                if np.any(line_d[i, cl] < r_lane):
                    rank += 1
    _standoff(plan_r, s, g, centres, radii, clearance_m)
    return orient, plan_r


def _standoff(plan_r: Array, s: Array, g: Array, centres: Array, radii: Array, clearance_m: float) -> None:
    """Shrink planning radii (in place) that would hold a start or goal inside."""
    ds = np.linalg.norm(s[:, None, :] - centres[None, :, :], axis=-1)
    dg = np.linalg.norm(g[:, None, :] - centres[None, :, :], axis=-1)
    near = np.minimum(ds, dg)
    floor = radii[None, :] + np.minimum(clearance_m, 0.5 * (near - radii[None, :]))
    plan_r[:] = np.maximum(np.minimum(plan_r, near - MIN_STANDOFF_M), floor)


def _route(s: Array, g: Array, centres: Array, radii: Array, orient: NDArray[np.int64], step: float, who: int) -> list[Array]:
    """The waypoints strictly between ``s`` and ``g`` of the shortest safe path."""
    if polyline_clearance(np.stack([s, g]), centres, radii * (1 - TOUCH_TOL)) >= 0:
        return []
    found = _tangent_graph_path(s, g, centres, radii, [(int(o),) for o in orient], step)
    if found is None:
        found = _tangent_graph_path(s, g, centres, radii, [(1, -1)] * len(radii), step)
    if found is None:
        raise PlanError(f"vehicle {who}: no safe path from ({s[0]:.1f}, {s[1]:.1f}) to ({g[0]:.1f}, {g[1]:.1f})")
    return found


def _tangent_graph_path(
    s: Array, g: Array, centres: Array, radii: Array, allowed: list[tuple[int, ...]], step: float
) -> list[Array] | None:
    """Dijkstra over tangent points; returns the arc waypoints of the best path, or None."""
    graph = _Graph(s, g, centres, radii * (1 - TOUCH_TOL))
    circles = [(z, o) for z in range(len(radii)) for o in allowed[z]]
    for z, o in circles:
        tt = tangent(s, 0.0, 0, centres[z], radii[z], o)
        if tt is not None:
            graph.straight(0, graph.node(tt[1], z, o, arrival=True))
        tt = tangent(centres[z], radii[z], o, g, 0.0, 0)
        if tt is not None:
            graph.straight(graph.node(tt[0], z, o, arrival=False), 1)
    for z1, o1 in circles:
        for z2, o2 in circles:
            tt = None if z1 == z2 else tangent(centres[z1], radii[z1], o1, centres[z2], radii[z2], o2)
            if tt is not None:
                graph.straight(graph.node(tt[0], z1, o1, arrival=False), graph.node(tt[1], z2, o2, arrival=True))
    graph.add_arcs(centres, radii, step)
    return _dijkstra(graph.edges)


class _Graph:
    """Tangent graph of one vehicle: node 0 is the start, node 1 the goal."""

    def __init__(self, s: Array, g: Array, centres: Array, check_r: Array) -> None:
        self.points: list[Array] = [s, g]
        self.circle: list[tuple[int, int, bool]] = [(-1, 0, False), (-1, 0, False)]  # zone, orientation, arrival?
        self.edges: list[list[tuple[int, float, Array | None]]] = [[], []]
        self.centres, self.check_r = centres, check_r
        self.straight(0, 1)

    def node(self, pt: Array, z: int, o: int, arrival: bool) -> int:
        self.points.append(pt)
        self.circle.append((z, o, arrival))
        self.edges.append([])
        return len(self.points) - 1

    def clear(self, pts: Array) -> bool:
        return polyline_clearance(pts, self.centres, self.check_r) >= 0

    def straight(self, a: int, b: int) -> None:
        pa, pb = self.points[a], self.points[b]
        if self.clear(np.stack([pa, pb])):
            self.edges[a].append((b, float(np.linalg.norm(pb - pa)), None))

    def add_arcs(self, centres: Array, radii: Array, step: float) -> None:
        """Arc edges from every arrival to every departure on the same circle and orientation."""
        by_circle: dict[tuple[int, int], tuple[list[int], list[int]]] = {}
        for idx, (z, o, arrival) in enumerate(self.circle):
            if z >= 0:
                arr, dep = by_circle.setdefault((z, o), ([], []))
                (arr if arrival else dep).append(idx)
        for (z, o), (arr, dep) in by_circle.items():
            dep = [b for b in dep if self.edges[b]]  # departures that lead somewhere
            for a in arr:
                phi_a = _angle(self.points[a], centres[z])
                for b in dep:
                    swept = sweep(phi_a, _angle(self.points[b], centres[z]), o)
                    verts = arc_vertices(centres[z], radii[z], phi_a, swept, o, step)
                    if self.clear(np.vstack([self.points[a], verts, self.points[b]])):
                        self.edges[a].append((b, radii[z] * swept, verts))


def _angle(p: Array, c: Array) -> float:
    return math.atan2(p[1] - c[1], p[0] - c[0])


def _dijkstra(edges: list[list[tuple[int, float, Array | None]]]) -> list[Array] | None:
    """Shortest path from node 0 to node 1; the arc waypoints along it, or None."""
    dist = {0: 0.0}
    prev: dict[int, tuple[int, Array | None]] = {}
    heap = [(0.0, 0)]
    done: set[int] = set()
    while heap:
        d, a = heapq.heappop(heap)
        if a in done:
            continue
        done.add(a)
        if a == 1:
            break
        for b, w, verts in edges[a]:
            nd = d + w
            if nd < dist.get(b, math.inf):
                dist[b] = nd
                prev[b] = (a, verts)
                heapq.heappush(heap, (nd, b))
    if 1 not in done:
        return None
    out: list[Array] = []
    node = 1
    while node != 0:
        node, verts = prev[node]
        if verts is not None:
            out[:0] = list(verts)
    return out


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
