"""The known-jammer optimum: what a planner that knew the true jammers would have flown.

Pure numpy, local metres. After a flight the report (``gcs.app.report``) measures every
vehicle against the shortest path from where it started to where it ended that never
enters a true danger disc (the paper's radius ``r_tau``, or the disc enclosing a sinr
jammer's true zone: ``models.world.field`` ``discs()``, no margin): tangent lines and exact arcs
round the discs (``tangent_graph.shortest_length``, either way round each disc, several
discs included; a disc the straight line misses costs nothing). The flown path over
that length is the path ratio; 1.0 is perfect knowledge flown with zero clearance, so a
real flight pays a little for its safety margin and for what it did not yet know.

The swarm's ratio is pooled (total flown over total optimum), so a vehicle that barely
moves does not weigh like one that flew round the zone. A vehicle whose start or end is
inside a true disc (a jammed vehicle stops there) has no optimum (None) and is left out.
"""
from __future__ import annotations

import math
from collections.abc import Mapping, Sequence

import numpy as np

from gcs.control.tangent_graph import shortest_length

Disc = tuple[float, float, float]  # x, y, radius (m)


def optimum_length_m(start: tuple[float, float], end: tuple[float, float], discs: Sequence[Disc]) -> float | None:
    """Length (m) of the shortest path from ``start`` to ``end`` outside every disc, or None
    when either end is inside one (or the discs wall it in)."""
    s, g = np.array(start, dtype=float), np.array(end, dtype=float)
    if not discs:
        return float(np.linalg.norm(g - s))
    centres = np.array([d[:2] for d in discs], dtype=float).reshape(-1, 2)
    radii = np.array([d[2] for d in discs], dtype=float)
    if np.any(np.linalg.norm(centres - s, axis=1) < radii) or np.any(np.linalg.norm(centres - g, axis=1) < radii):
        return None
    length = shortest_length(s, g, centres, radii)
    return float(length) if math.isfinite(length) else None


def pooled_ratio(flown_m: Mapping[int, float], optimum_m: Mapping[int, float | None]) -> float | None:
    """Total flown over total optimum, over the vehicles that have an optimum; None if none does.

    A vehicle that ends where it started (optimum 0) adds what it flew to the total only."""
    keys = [k for k, v in optimum_m.items() if v is not None and k in flown_m]
    total_opt = sum(float(optimum_m[k] or 0.0) for k in keys)
    if not keys or total_opt <= 0.0:
        return None
    return sum(float(flown_m[k]) for k in keys) / total_opt


def worst_ratio(flown_m: Mapping[int, float], optimum_m: Mapping[int, float | None], min_optimum_m: float = 1.0) -> float | None:
    """The largest one-vehicle ratio among those whose optimum is at least ``min_optimum_m``."""
    ratios = [float(flown_m[k]) / float(v) for k, v in optimum_m.items()
              if v is not None and v >= min_optimum_m and k in flown_m]
    return max(ratios) if ratios else None
