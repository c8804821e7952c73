"""Which side of each zone cluster a vehicle passes, and in which lane (steps 2 and 3 of
``gcs.control.planner.plan``). Pure numpy, local frame (x east, y north, metres).

*Sides.* Overlapping zones form a cluster (``clusters``). For each cluster a vehicle
passes on the side it is already on: if the cluster's centre lies left of its straight
line to the goal it keeps the cluster on its left (goes round it counter-clockwise,
i.e. passes right), and the other way round. Vehicles left of the line through the zone
centre along the travel direction therefore go left, the others right: the swarm splits.
Two vehicles in file may cross on one side; the planner's untangling search sends one
round the other side only where that costs less than the crossing (until session 7 the
follower of a pair always took the other side: a vehicle 60 m to one side of a 160 m
zone flew 437 m round the far side where 306 m would do; sweep seed 1, scenario 1008,
one vehicle 2.06 times its optimum).

*Lanes.* On each side the threatened vehicles are ranked from the inside out (by how far
their straight path misses the centre; a leading vehicle counts as slightly further in),
and the k-th one keeps ``k * lane_m`` further out (``_lane_groups``). Nested detours do
not cross, which the shared shortest path round one disc would (every vehicle would hug
the same arc).

``sides_and_lanes`` turns this into what the tangent-graph search takes: per vehicle and
zone the orientation to go round it and the planning radius. The planner's untangling
search departs from the default through ``flips`` (a vehicle to the other side of a
cluster) and ``swaps`` (two vehicles' lanes exchanged).
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from gcs.control.geometry import segment_point_distance

Array = NDArray[np.float64]

# Distances kept between a start/goal and its planning circle (m), so tangents exist.
MIN_STANDOFF_M = 0.1
# A vehicle keeps the side it goes round a cluster on while the cluster's centre lies within
# this share of its largest radius of the vehicle's straight line (the hysteresis of the sides).
KEEP_SIDE_SHARE = 0.5


@dataclass
class Scene:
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
    # per vehicle and cluster: the side (+1 ccw, -1 cw) its path flown so far goes round it,
    # 0 where it has none (``passing_sides``); kept while the zone has not moved far across
    keep: NDArray[np.int64] | None = None


def clusters(centres: Array, radii: Array) -> list[list[int]]:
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


def sides_and_lanes(scene: Scene, flips: frozenset[tuple[int, int]] = frozenset(),
                    swaps: frozenset[tuple[int, int, int]] = frozenset()) -> tuple[NDArray[np.int64], Array, dict[int, set[int]]]:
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
        if scene.keep is not None:  # a side once taken is kept (no flip-flop) unless the centre moved well across
            kept = scene.keep[:, ci]
            hold = (kept != 0) & (np.abs(miss) < KEEP_SIDE_SHARE * float(np.max(radii[cl])))
            side = np.where(hold, kept, side)
        for i, cj in flips:
            if cj == ci:
                side[i] = -side[i]
        orient[:, cl] = side[:, None]
        pushed: set[int] = set()
        for sgn in (1, -1):
            lanes = _lane_groups(np.flatnonzero(side == sgn), sgn * miss, along, scene.lane_m)
            _apply_swaps(lanes, [(i, j) for i, j, cj in swaps if cj == ci])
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


def _standoff(plan_r: Array, s: Array, g: Array, centres: Array, radii: Array, clearance_m: float) -> None:
    """Shrink planning radii (in place) that would hold a start or goal inside."""
    ds = np.linalg.norm(s[:, None, :] - centres[None, :, :], axis=-1)
    dg = np.linalg.norm(g[:, None, :] - centres[None, :, :], axis=-1)
    near = np.minimum(ds, dg)
    floor = radii[None, :] + np.minimum(clearance_m, 0.5 * (near - radii[None, :]))
    plan_r[:] = np.maximum(np.minimum(plan_r, near - MIN_STANDOFF_M), floor)


def passing_sides(ahead: list[Array | None], centres: Array, radii: Array, groups: list[list[int]]) -> NDArray[np.int64]:
    """(n, clusters): the side each polyline of ``ahead`` (the vehicle's position, then its path,
    or None) goes round each cluster on, +1 with the centre on its left (ccw), -1 on its right;
    0 where the polyline comes no nearer than two radii, or passes within half a radius of the
    centre (through it: no side taken)."""
    out = np.zeros((len(ahead), len(groups)), dtype=np.int64)
    for ci, cl in enumerate(groups):
        ref = np.average(centres[cl], axis=0, weights=radii[cl] + 1e-9)
        r = float(np.max(radii[cl]))
        for i, pts in enumerate(ahead):
            if pts is None or len(pts) < 2:
                continue
            a, b = pts[:-1], pts[1:]
            d = b - a
            L2 = np.einsum("nd,nd->n", d, d)
            t = np.clip(np.einsum("nd,nd->n", ref - a, d) / np.where(L2 > 0, L2, 1.0), 0.0, 1.0)
            near = a + t[:, None] * d
            dist = np.linalg.norm(near - ref, axis=1)
            k = int(np.argmin(dist))
            if 0.5 * r <= dist[k] <= 2.0 * r and L2[k] > 0:
                rel = ref - near[k]
                out[i, ci] = 1 if d[k, 0] * rel[1] - d[k, 1] * rel[0] > 0 else -1
    return out
