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


def signed_distance(points: ArrayLike, centre: tuple[float, float], radii: NDArray[np.float64]) -> NDArray[np.float64]:
    """Distance (m) from each point (..., 2) to the star polygon ``radii`` round ``centre``,
    negative inside; +inf when the polygon is empty (every radius 0)."""
    p = np.asarray(points, dtype=float)
    shape = p.shape[:-1]
    if not np.any(radii > 0):
        return np.full(shape, math.inf)
    c = np.asarray(centre, dtype=float)
    u = directions(len(radii))
    a = c + radii[:, None] * u  # vertices (A, 2)
    b = np.roll(a, -1, axis=0)
    ab = b - a
    ab2 = np.maximum(np.sum(ab * ab, axis=1), 1e-18)
    flat = p.reshape(-1, 2)
    out = np.empty(len(flat))
    n = len(radii)
    for s in range(0, len(flat), _CHUNK):
        q = flat[s:s + _CHUNK]
        ap = q[:, None, :] - a[None, :, :]  # (B, A, 2)
        t = np.clip(np.sum(ap * ab, axis=2) / ab2, 0.0, 1.0)
        d = np.linalg.norm(ap - t[..., None] * ab, axis=2).min(axis=1)
        # inside: on the centre's side of the edge of the sector the point lies in
        rel = q - c
        k = np.floor((np.arctan2(rel[:, 1], rel[:, 0]) % (2.0 * math.pi)) / (2.0 * math.pi) * n).astype(int) % n
        e0, e = a[k], ab[k]
        cross_q = e[:, 0] * (q[:, 1] - e0[:, 1]) - e[:, 1] * (q[:, 0] - e0[:, 0])
        cross_c = e[:, 0] * (c[1] - e0[:, 1]) - e[:, 1] * (c[0] - e0[:, 0])
        inside = (cross_q * cross_c > 0) | (np.hypot(rel[:, 0], rel[:, 1]) < 1e-9)
        out[s:s + _CHUNK] = np.where(inside, -d, d)
    return out.reshape(shape)
