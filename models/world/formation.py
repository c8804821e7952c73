"""Formation slots: where each of N vehicles sits relative to the formation's centre."""
from __future__ import annotations

import math

import numpy as np
from numpy.typing import NDArray

FORMATIONS = ("triangle", "line", "grid")


def slots(n: int, kind: str = "triangle", spacing_m: float = 10.0, heading_rad: float = 0.0) -> NDArray[np.float64]:
    """Offsets (n, 2) in metres of n vehicles around their centroid.

    ``triangle``: rows of 1, 2, 3, ... vehicles, the apex leading along the heading
    (the paper's six-UAV triangle). ``line``: abreast, across the heading.
    ``grid``: a square-ish block. ``heading_rad`` is measured from +x (east) toward +y.
    """
    if n < 1:
        raise ValueError("a formation needs at least one vehicle")
    if kind == "triangle":
        pts = _triangle(n, spacing_m)
    elif kind == "line":
        pts = [(0.0, (i - (n - 1) / 2) * spacing_m) for i in range(n)]
    elif kind == "grid":
        cols = math.ceil(math.sqrt(n))
        pts = [(-(i // cols) * spacing_m, (i % cols - (cols - 1) / 2) * spacing_m) for i in range(n)]
    else:
        raise ValueError(f"unknown formation {kind!r}; known: {', '.join(FORMATIONS)}")
    a = np.array(pts, dtype=float)
    a -= a.mean(axis=0)
    c, s = math.cos(heading_rad), math.sin(heading_rad)
    rot = np.array([[c, -s], [s, c]])
    return a @ rot.T


def _triangle(n: int, spacing_m: float) -> list[tuple[float, float]]:
    pts: list[tuple[float, float]] = []
    row = 0
    while len(pts) < n:
        for i in range(row + 1):
            if len(pts) == n:
                break
            # along-track back by row * spacing*sqrt(3)/2, across-track centred
            pts.append((-row * spacing_m * math.sqrt(3) / 2, (i - row / 2) * spacing_m))
        row += 1
    return pts
