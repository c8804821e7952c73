"""Star-shaped contours round a point: the true edge of a jammer's zone, for any loss field.

Pure numpy. A zone is described from its jammer outwards: along ``ANGLES`` rays (every
degree) the outermost radius still inside, found on a geometric scan of
``SCAN_POINTS`` radii and refined by ``BISECT`` bisections. The polygon through those
points is the zone; a bay the rays cannot see (a zone that is not star-shaped round its
jammer) is counted inside, so the polygon never leaves out any of the zone a ray meets.
"""
from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass, field

import numpy as np
from numpy.typing import ArrayLike, NDArray

ANGLES = 360
SCAN_POINTS = 160
BISECT = 24
R_MIN_M = 0.05  # innermost radius scanned
_CHUNK = 8192  # points per block in ``signed_distance`` (memory: block x ANGLES)

Inside = Callable[[NDArray[np.float64]], NDArray[np.bool_]]  # points (..., 2) -> inside (...)


def directions(n: int = ANGLES) -> NDArray[np.float64]:
    """Unit vectors (n, 2) at angles 0, 2 pi / n, ..."""
    t = np.linspace(0.0, 2.0 * math.pi, n, endpoint=False)
    return np.stack([np.cos(t), np.sin(t)], axis=1)


def star_radii(inside: Inside, centre: tuple[float, float], r_max: float,
               n_angles: int = ANGLES) -> tuple[NDArray[np.float64], bool]:
    """Outermost inside radius (m) along each ray from ``centre`` (0 where a ray meets no
    inside point), and whether any ray was still inside at ``r_max`` (scan further)."""
    c = np.asarray(centre, dtype=float)
    u = directions(n_angles)
    r = np.geomspace(R_MIN_M, max(r_max, 2.0 * R_MIN_M), SCAN_POINTS)
    ins = inside(c + r[None, :, None] * u[:, None, :])  # (A, K)
    hit = ins.any(axis=1)
    last = SCAN_POINTS - 1 - np.argmax(ins[:, ::-1], axis=1)
    saturated = bool(np.any(hit & (last == SCAN_POINTS - 1)))
    lo = r[last]
    hi = r[np.minimum(last + 1, SCAN_POINTS - 1)]
    for _ in range(BISECT):
        mid = 0.5 * (lo + hi)
        m_in = inside(c + mid[:, None] * u)
        lo, hi = np.where(m_in, mid, lo), np.where(m_in, hi, mid)
    return np.where(hit, lo, 0.0), saturated


@dataclass(frozen=True)
class StarPolygon:
    """The polygon through ``radii`` (one per ray of ``directions``) round ``centre``,
    with its edges precomputed for ``signed_distance``."""

    centre: tuple[float, float]
    radii: NDArray[np.float64]
    a: NDArray[np.float64] = field(init=False, repr=False)  # vertices (A, 2)
    ab: NDArray[np.float64] = field(init=False, repr=False)  # edges to the next vertex (A, 2)
    ab2: NDArray[np.float64] = field(init=False, repr=False)  # their squared lengths (A,)
    cross_c: NDArray[np.float64] = field(init=False, repr=False)  # the centre's side of each edge (A,)

    def __post_init__(self) -> None:
        c = np.asarray(self.centre, dtype=float)
        a = c + self.radii[:, None] * directions(len(self.radii))
        ab = np.roll(a, -1, axis=0) - a
        object.__setattr__(self, "a", a)
        object.__setattr__(self, "ab", ab)
        object.__setattr__(self, "ab2", np.maximum(np.sum(ab * ab, axis=1), 1e-18))
        object.__setattr__(self, "cross_c", ab[:, 0] * (c[1] - a[:, 1]) - ab[:, 1] * (c[0] - a[:, 0]))

    def signed_distance(self, points: ArrayLike) -> NDArray[np.float64]:
        """Distance (m) from each point (..., 2) to the polygon, negative inside; +inf when
        the polygon is empty (every radius 0)."""
        p = np.asarray(points, dtype=float)
        shape = p.shape[:-1]
        if not np.any(self.radii > 0):
            return np.full(shape, math.inf)
        flat = p.reshape(-1, 2)
        out = np.empty(len(flat))
        n, (cx, cy) = len(self.radii), self.centre
        ax, ay, bx, by = self.a[:, 0], self.a[:, 1], self.ab[:, 0], self.ab[:, 1]
        for s in range(0, len(flat), _CHUNK):
            qx, qy = flat[s:s + _CHUNK, 0:1], flat[s:s + _CHUNK, 1:2]  # (B, 1)
            px, py = qx - ax, qy - ay  # (B, A)
            t = np.clip((px * bx + py * by) / self.ab2, 0.0, 1.0)
            ex, ey = px - t * bx, py - t * by
            d = np.sqrt(np.min(ex * ex + ey * ey, axis=1))
            # inside: on the centre's side of the edge of the sector the point lies in
            rx, ry = qx[:, 0] - cx, qy[:, 0] - cy
            k = np.floor((np.arctan2(ry, rx) % (2.0 * math.pi)) / (2.0 * math.pi) * n).astype(int) % n
            cross_q = bx[k] * (qy[:, 0] - ay[k]) - by[k] * (qx[:, 0] - ax[k])
            inside = (cross_q * self.cross_c[k] > 0) | (np.hypot(rx, ry) < 1e-9)
            out[s:s + _CHUNK] = np.where(inside, -d, d)
        return out.reshape(shape)


def signed_distance(points: ArrayLike, centre: tuple[float, float], radii: NDArray[np.float64]) -> NDArray[np.float64]:
    """Distance (m) from each point (..., 2) to the star polygon ``radii`` round ``centre``,
    negative inside; +inf when the polygon is empty (every radius 0)."""
    return StarPolygon(centre, radii).signed_distance(points)
