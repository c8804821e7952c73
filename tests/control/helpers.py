"""Helpers of the control tests: an estimator that believes what the test says, and an
independent test of crossing paths."""
from __future__ import annotations

import numpy as np

from models.estimator.snapshot import Estimate, JammerEstimate, Snapshot


class Fixed:
    """An estimator that believes what the test says."""

    def __init__(self) -> None:
        self.est = Estimate(jammers=[], informative=False)

    def set(self, x: float, y: float, r_tau: float = 20.0, std: float = 1.0) -> None:
        self.est = Estimate(jammers=[JammerEstimate(x, y, 0.966, r_tau, np.eye(2) * std**2, 0.2)], informative=True)

    def update(self, snapshot: Snapshot) -> Estimate:
        return self.est


def seg_cross(p1, p2, q1, q2) -> bool:
    """Independent segment test (the test does not trust gcs.control.geometry): any shared point."""
    def orient(a, b, c):
        return (b[0] - a[0]) * (c[1] - a[1]) - (b[1] - a[1]) * (c[0] - a[0])

    def on(a, b, c):
        return min(a[0], b[0]) - 1e-9 <= c[0] <= max(a[0], b[0]) + 1e-9 and min(a[1], b[1]) - 1e-9 <= c[1] <= max(a[1], b[1]) + 1e-9

    d1, d2, d3, d4 = orient(q1, q2, p1), orient(q1, q2, p2), orient(p1, p2, q1), orient(p1, p2, q2)
    if ((d1 > 0) != (d2 > 0)) and ((d3 > 0) != (d4 > 0)) and 0 not in (d1, d2, d3, d4):
        return True
    return any(abs(d) < 1e-9 and on(a, b, c) for d, a, b, c in ((d1, q1, q2, p1), (d2, q1, q2, p2), (d3, p1, p2, q1), (d4, p1, p2, q2)))


def crossing_pairs(starts: np.ndarray, paths: list[np.ndarray]) -> list[tuple[int, int]]:
    polys = [np.vstack([s, p]) for s, p in zip(starts, paths)]
    out = []
    for i in range(len(polys)):
        for j in range(i + 1, len(polys)):
            a, b = polys[i], polys[j]
            if any(seg_cross(a[k], a[k + 1], b[m], b[m + 1]) for k in range(len(a) - 1) for m in range(len(b) - 1)):
                out.append((i, j))
    return out
