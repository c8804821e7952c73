"""Shortest paths round discs for one vehicle: the tangent graph (pure numpy).

Nodes are the start, the goal and the tangent points on every disc, each with the
orientation the vehicle goes round that disc (+1 counter-clockwise); edges are the
common tangents that enter no disc and the arcs between tangent points on one disc
that enter no other. Dijkstra on exact lengths; each arc of the winner becomes the
vertices of its circumscribed polygon (``geometry.arc_vertices``).
"""
from __future__ import annotations

import heapq
import math

import numpy as np
from numpy.typing import NDArray

from gcs.control.geometry import arc_vertices, polyline_clear, sweep, tangent

Array = NDArray[np.float64]

# Legs are accepted when they come no closer than this fraction of a radius inside a
# planning circle: tangent legs touch it by construction (round-off only).
TOUCH_TOL = 1e-7


def route(s: Array, g: Array, centres: Array, radii: Array, orient: NDArray[np.int64], step: float) -> list[Array] | None:
    """The waypoints strictly between ``s`` and ``g`` of the shortest path outside every
    disc (``radii`` m), going round disc z with orientation ``orient[z]`` if it can, with
    either if it must; None when there is no such path. ``step``: most radians per arc waypoint."""
    if polyline_clear(np.stack([s, g]), _discs(centres, radii * (1 - TOUCH_TOL))):
        return []
    found = _tangent_graph_path(s, g, centres, radii, [(int(o),) for o in orient], step)
    if found is None:
        found = _tangent_graph_path(s, g, centres, radii, [(1, -1)] * len(radii), step)
    return None if found is None else found[1]


def shortest_length(s: Array, g: Array, centres: Array, radii: Array) -> float:
    """The exact length (m) of the shortest path from ``s`` to ``g`` outside every disc
    (tangent lines and true arcs, either way round each disc); ``inf`` when walled in.
    The arcs are checked against the other discs through a fine polygon (1 deg) only."""
    if polyline_clear(np.stack([s, g]), _discs(centres, radii * (1 - TOUCH_TOL))):
        return float(np.linalg.norm(g - s))
    found = _tangent_graph_path(s, g, centres, radii, [(1, -1)] * len(radii), math.radians(1.0))
    return math.inf if found is None else float(found[0])


def _tangent_graph_path(
    s: Array, g: Array, centres: Array, radii: Array, allowed: list[tuple[int, ...]], step: float
) -> tuple[float, list[Array]] | None:
    """Dijkstra over tangent points; the best path's exact length (m, true arcs) and its
    arc waypoints, or None."""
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
        self.discs = _discs(centres, check_r)
        self.straight(0, 1)

    def node(self, pt: Array, z: int, o: int, arrival: bool) -> int:
        self.points.append(pt)
        self.circle.append((z, o, arrival))
        self.edges.append([])
        return len(self.points) - 1

    def clear(self, pts: Array) -> bool:
        return polyline_clear(pts, self.discs)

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


def _discs(centres: Array, radii: Array) -> list[tuple[float, float, float]]:
    return [(float(x), float(y), float(r)) for (x, y), r in zip(centres, radii)]


def _angle(p: Array, c: Array) -> float:
    return math.atan2(p[1] - c[1], p[0] - c[0])


def _dijkstra(edges: list[list[tuple[int, float, Array | None]]]) -> tuple[float, list[Array]] | None:
    """Shortest path from node 0 to node 1: its length (m) and the arc waypoints along it, or None."""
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
    return dist[1], out
