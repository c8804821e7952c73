"""Minimum-cost matching of vehicles to formation slots (pure numpy).

``min_cost_assignment`` is the Hungarian algorithm (shortest augmenting paths, O(N^3)),
exact and fast enough for a few hundred vehicles; ``order_assignment`` matches by order
across and then along a direction, for swarms too large for it.
"""
from __future__ import annotations

import numpy as np
from numpy.typing import NDArray

Array = NDArray[np.float64]


def order_assignment(p: Array, s: Array) -> NDArray[np.int64]:
    """``perm[i]``: the slot of vehicle i, both ranked across then along the travel direction."""
    u = s.mean(axis=0) - p.mean(axis=0)
    u = u / (np.linalg.norm(u) or 1.0)
    n = np.array([-u[1], u[0]])

    def order(q: Array) -> NDArray[np.int64]:
        rel = q - q.mean(axis=0)
        return np.lexsort((np.round(rel @ u, 6), np.round(rel @ n, 6)))

    perm = np.empty(len(p), dtype=np.int64)
    perm[order(p)] = order(s)
    return perm


def min_cost_assignment(cost: Array) -> NDArray[np.int64]:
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
