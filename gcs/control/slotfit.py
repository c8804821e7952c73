"""Which formation slots read-back missions were flying to (pure; used by ``gcs.fleet.takeover``).

A restarted GCS reads each vehicle's mission back; the last waypoint is where the old
GCS sent it, but not always its slot: a path the planner cut short of a slot inside a
danger zone, or a safe-stop fallback, ends elsewhere. ``fit_formation`` finds the
formation those ends belong to: the formation of ``n`` slots (kind and spacing from the
config) at a target and heading that put the most ends on a slot. The configured target
is tried first; a target moved by an operator (``set-target``) is found from the ends
themselves (one end at a slot fixes the target for each heading), and replaces the
configured one only when at least ``MIN_MOVED_INLIERS`` ends agree on it and more ends
sit on its slots. ``snap`` then gives each end the nearest free slot of that formation,
and refuses ends farther than ``SNAP_MAX_M`` from every free slot (no mission of ours).
Positions are local metres, headings radians from +x toward +y.
"""
from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from models.world import formation

Array = NDArray[np.float64]
# Headings tried (a 0.5 degree grid).
HEADING_STEPS = 720
# An end this near a slot is on it (m): read-back positions are exact to about 1 cm,
# the heading grid adds up to ~0.2 m on a 25 m wide formation.
ON_SLOT_M = 1.5
# An end this far from every free slot is no slot of ours (m): a path cut short by a
# zone over its slot ends about the zone's radius plus the planning pad away.
SNAP_MAX_M = 75.0
# A target other than the configured one is taken from the ends only when this many agree.
MIN_MOVED_INLIERS = 2
# Ends tried as the one on a slot when the target moved (each of them fixes the target).
MAX_ANCHORS = 4


@dataclass(frozen=True)
class FormationFit:
    """The formation the ends fit best: its target (m), heading (rad), slots (n, 2) (m),
    how many ends lie on a slot, and whether the target is the configured one."""

    target: tuple[float, float]
    heading: float
    slots: Array
    inliers: int
    configured: bool


def offsets(n: int, kind: str, spacing_m: float) -> tuple[Array, Array]:
    """Headings (H,) and the formation's slot offsets at each (H, n, 2) (m)."""
    headings = np.linspace(0.0, 2 * math.pi, HEADING_STEPS, endpoint=False)
    return headings, np.stack([formation.slots(n, kind, spacing_m, float(h)) for h in headings])


def _score(ends: Array, slots: Array) -> tuple[Array, Array]:
    """Per candidate's slots (H, n, 2): ends on a slot, and the summed distance capped at SNAP_MAX_M."""
    d = np.linalg.norm(ends[None, :, None, :] - slots[:, None, :, :], axis=-1).min(axis=2)
    return (d <= ON_SLOT_M).sum(axis=1), np.minimum(d, SNAP_MAX_M).sum(axis=1)


def _best(ends: Array, targets: Array, offsets: Array) -> tuple[int, int, float]:
    """Of targets (H, 2) paired with offsets (H, n, 2): (index, inliers, cost) of the best."""
    inl, cost = _score(ends, targets[:, None, :] + offsets)
    i = int(np.lexsort((cost, -inl))[0])
    return i, int(inl[i]), float(cost[i])


def fit_formation(ends: Array, n: int, kind: str, spacing_m: float, target: tuple[float, float]) -> FormationFit:
    """The formation of ``n`` slots that read-back ends (k, 2) fit best (module docstring)."""
    ends = np.asarray(ends, dtype=float).reshape(-1, 2)
    n = max(n, len(ends), 1)
    headings, offs = offsets(n, kind, spacing_m)
    cfg = np.broadcast_to(np.asarray(target, dtype=float), (len(headings), 2))
    i, inl, cost = _best(ends, cfg, offs)
    best = (inl, -cost, tuple(cfg[i]), i, True)
    if MIN_MOVED_INLIERS <= len(ends) > best[0]:
        for e, j in ((e, j) for e in ends[:MAX_ANCHORS] for j in range(n)):
            if best[0] == len(ends):
                break  # every end on a slot: nothing fits better
            ts = e[None, :] - offs[:, j, :]  # this end on slot j: the target is e minus slot j's offset
            k, inl, cost = _best(ends, ts, offs)
            if inl >= MIN_MOVED_INLIERS and inl > best[0]:
                best = (inl, -cost, tuple(ts[k]), k, False)
    inl, _, t, h, configured = best
    tgt = np.asarray(t, dtype=float)
    if not configured:  # refine: the target the on-slot ends agree on
        slots = tgt + offs[h]
        d = np.linalg.norm(ends[:, None, :] - slots[None], axis=-1)
        on = d.min(axis=1) <= ON_SLOT_M
        tgt = (ends[on] - offs[h][d[on].argmin(axis=1)]).mean(axis=0)
    return FormationFit((float(tgt[0]), float(tgt[1])), float(headings[h]), tgt + offs[h], int(inl), configured)


def snap(ends: Array, slots: Array) -> list[int | None]:
    """Each end's slot (row of ``slots``), distinct, nearest first; None when every free
    slot is farther than ``SNAP_MAX_M`` (not a slot of this formation)."""
    ends = np.asarray(ends, dtype=float).reshape(-1, 2)
    d = np.linalg.norm(ends[:, None, :] - np.asarray(slots, dtype=float)[None], axis=-1)
    out: list[int | None] = [None] * len(ends)
    free = np.ones(d.shape[1], dtype=bool)
    for i in np.argsort(d.min(axis=1), kind="stable"):
        if not free.any():
            break
        dd = np.where(free, d[i], np.inf)
        j = int(np.argmin(dd))
        if dd[j] <= SNAP_MAX_M:
            out[int(i)] = j
            free[j] = False
    return out
