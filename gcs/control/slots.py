"""Formation slots: where at the target each vehicle's path ends, in every case that picks them.

A *slot* is one point (local metres, x east, y north) of the formation at the target:
``target + models.world.formation.slots(n, kind, spacing_m, heading)``, the ``n`` slots
of formation ``kind`` with its front towards ``heading`` (radians from +x toward +y).
Each vehicle not lost holds one (the controller's ``goals``), and its path ends there
unless a zone covers it. The cases differ only in the heading and in which vehicle takes
which slot:

- *A first plan, a new operator target* (``formation_goals``): heading from the
  vehicles' centroid to the target (``facing``); slots go to vehicles by the least total
  distance (``assign_slots``), so no two straight paths cross.
- *One part of a larger swarm* (``part_goals``, config ``swarm_size``): the formation of
  the whole swarm, facing the target from the centroid of every vehicle known (own and
  heard from the other parts, ``gcs.edge.peers``); slot r goes to the r-th smallest
  sysid. Every part applies the rule alike with nothing exchanged but telemetry, and
  ranks are unique, so no two parts claim one slot.
- *Missions read back after a GCS restart* (``settle_slots``): the missions' ends are
  fitted to one formation (``fit_formation``: the heading on a 0.5 degree grid, at the
  configured target or one an operator moved) and each end snapped to its nearest free
  slot (``snap``); an end far from every slot is no mission of ours.
- *Vehicles left without a slot after a restart* (``free_goals``): the formation whose
  slots the others hold (the grid heading that fits them best), its free slots going to
  them by the least total distance.

Pure numpy; no I/O, no clock.
"""
from __future__ import annotations

import math
from collections.abc import Iterable, Sequence
from dataclasses import dataclass
from typing import TYPE_CHECKING, Any

import numpy as np
from numpy.typing import ArrayLike, NDArray

from gcs.control import safety
from gcs.control.planner import as_points
from models.world import formation

if TYPE_CHECKING:
    from gcs.control.controller import ControlParams

Array = NDArray[np.float64]
Slot = tuple[float, float]

# Swarms up to this size are assigned exactly (Hungarian, O(N^3)); larger ones by order.
HUNGARIAN_MAX_N = 300
# Headings tried when fitting a formation (a 0.5 degree grid).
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


# ---- the formation at a target -------------------------------------------------------
def facing(points: ArrayLike, target: ArrayLike, n: int, kind: str, spacing_m: float) -> Array:
    """The ``n`` slots (n, 2) at ``target``, the formation facing it from the centroid of ``points`` (k, 2)."""
    t = np.asarray(target, dtype=float).reshape(2)
    c = np.asarray(points, dtype=float).reshape(-1, 2).mean(axis=0)
    return t + formation.slots(n, kind, spacing_m, math.atan2(t[1] - c[1], t[0] - c[0]))


def heading_grid(n: int, kind: str, spacing_m: float) -> tuple[Array, Array]:
    """Headings (H,) and the formation's slot offsets at each (H, n, 2) (m)."""
    headings = np.linspace(0.0, 2 * math.pi, HEADING_STEPS, endpoint=False)
    return headings, np.stack([formation.slots(n, kind, spacing_m, float(h)) for h in headings])


def _slot(row: ArrayLike) -> Slot:
    x, y = np.asarray(row, dtype=float).reshape(2)
    return float(x), float(y)


# ---- a first plan, a part of a swarm ------------------------------------------------
def formation_goals(positions: Sequence[tuple[float, float]], target: tuple[float, float], kind: str,
                    spacing_m: float) -> list[Slot]:
    """Each vehicle's slot (local m, in the order of ``positions``) in formation ``kind`` at
    ``target``, facing it from the vehicles' centroid; least total distance."""
    pos = np.asarray(positions, dtype=float).reshape(-1, 2)
    if not len(pos):
        return []
    slots = facing(pos, target, len(pos), kind, spacing_m)
    perm = assign_slots(pos, target, slots)
    return [_slot(slots[perm[i]]) for i in range(len(pos))]


def part_goals(own: Sequence[tuple[int, float, float]], remote: Sequence[tuple[int, float, float]],
               swarm_size: int, target: tuple[float, float], kind: str = "triangle",
               spacing_m: float = 10.0) -> dict[int, Slot] | None:
    """Formation slots at ``target`` for this part's vehicles, ``{sysid: (x, y)}`` in metres.

    The formation is the whole swarm's (``swarm_size``, or every vehicle known if more),
    facing the target from the centroid of every known vehicle (``own`` and ``remote``,
    ``(sysid, x, y)``), and the vehicle with the r-th smallest sysid of all known takes
    slot r: a swarm laid out at the start in sysid order (the stub, ArduPilot
    multi-instance SITL) thereby keeps its lateral order and no two straight paths cross.
    None while fewer than ``swarm_size`` vehicles are known (the other parts are not heard yet)."""
    everyone = {s: (x, y) for s, x, y in remote}
    everyone.update({s: (x, y) for s, x, y in own})
    if len(everyone) < swarm_size or not own:
        return None
    slots = facing(np.array(list(everyone.values()), dtype=float), target, len(everyone), kind, spacing_m)
    rank = {s: r for r, s in enumerate(sorted(everyone))}
    return {s: _slot(slots[rank[s]]) for s, _, _ in own}


# ---- assignment ----------------------------------------------------------------------
def assign_slots(positions: ArrayLike, target_center: ArrayLike, slots: ArrayLike) -> NDArray[np.int64]:
    """Which slot each vehicle takes: ``perm[i]`` is vehicle i's row of ``slots``.

    ``slots`` (N, 2) are absolute positions at the target, or offsets from
    ``target_center`` (taken as offsets when their centroid is nearer the origin than
    the target). The assignment minimises the total straight-line distance (Hungarian
    algorithm, N <= ``HUNGARIAN_MAX_N``); such an assignment never has two straight paths
    crossing (uncrossing two would shorten the sum), so the swarm keeps its lateral order;
    of equal sums the one with the most even distances wins (a translated formation maps
    onto itself). Larger swarms are matched by their order across and along the travel direction.
    """
    p = as_points(positions, "positions")
    s = as_points(slots, "slots")
    t = np.asarray(target_center, dtype=float).reshape(2)
    if s.shape != p.shape:
        raise ValueError(f"slots {s.shape} do not match positions {p.shape}")
    if np.linalg.norm(s.mean(axis=0)) < np.linalg.norm(s.mean(axis=0) - t):
        s = s + t
    if len(p) <= HUNGARIAN_MAX_N:
        d = np.linalg.norm(p[:, None, :] - s[None, :, :], axis=-1)
        # Ties (vehicles in file behind one another) go to the most even distances, i.e.
        # a translated formation keeps its shape and a follower never flies through the
        # slot where its leader stops. The term moves the sum by < 1e-7 of the longest leg.
        return min_cost_assignment(d + 1e-7 * d * d / max(float(d.max()), 1e-9))
    return order_assignment(p, s)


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
    """Min-cost perfect matching of a square cost matrix: ``perm[i]`` is row i's column
    (the Hungarian algorithm by shortest augmenting paths, O(N^3))."""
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


# ---- after a restart: the missions read back -----------------------------------------
def _nearest(ends: Array, slots: Array) -> Array:
    """Per candidate's slots (H, n, 2): each end's (k, 2) distance to its nearest slot (H, k) (m)."""
    return np.linalg.norm(ends[None, :, None, :] - slots[:, None, :, :], axis=-1).min(axis=2)


def _score(ends: Array, slots: Array) -> tuple[Array, Array]:
    """Per candidate's slots (H, n, 2): ends on a slot, and the summed distance capped at SNAP_MAX_M."""
    d = _nearest(ends, slots)
    return (d <= ON_SLOT_M).sum(axis=1), np.minimum(d, SNAP_MAX_M).sum(axis=1)


def _best(ends: Array, targets: Array, offsets: Array) -> tuple[int, int, float]:
    """Of targets (H, 2) paired with offsets (H, n, 2): (index, inliers, cost) of the best."""
    inl, cost = _score(ends, targets[:, None, :] + offsets)
    i = int(np.lexsort((cost, -inl))[0])
    return i, int(inl[i]), float(cost[i])


def fit_formation(ends: Array, n: int, kind: str, spacing_m: float, target: tuple[float, float]) -> FormationFit:
    """The formation of ``n`` slots that read-back ends (k, 2) fit best: the one that puts
    the most ends on a slot (``ON_SLOT_M``), then the least summed distance. The
    configured ``target`` is tried first; a target an operator moved is found from the
    ends themselves (one end on a slot fixes the target for each heading) and wins only
    when at least ``MIN_MOVED_INLIERS`` ends agree on it and more ends sit on its slots."""
    ends = np.asarray(ends, dtype=float).reshape(-1, 2)
    n = max(n, len(ends), 1)
    headings, offs = heading_grid(n, kind, spacing_m)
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


def settle_slots(paths: dict[int, Array], where: dict[int, tuple[tuple[float, float], int]], n: int,
                 params: ControlParams, zones: list[Any]) -> tuple[dict[int, Slot], dict[int, str], Slot | None]:
    """The formation slots of read-back missions (``paths``: sysid -> waypoints (M, 2), m).

    Their ends are fitted to one formation of ``n`` (``fit_formation``) and each end
    snapped to its slot (``snap``); the read-back path is kept (a path cut short of its
    slot is re-planned to it once the slot is clear, as in flight). Refused, with why: a
    mission ending far from every slot (not ours), or whose path ahead fails
    ``safety.check_plan`` from where the vehicle is (``where``: sysid -> (position m,
    mission item)). Returns each kept mission's slot, the refused, and the target the
    missions fit when it is not the configured one (None when it is)."""
    if not paths:
        return {}, {}, None
    sysids = sorted(paths)
    ends = np.array([paths[s][-1] for s in sysids], dtype=float)
    fit = fit_formation(ends, n, params.formation, params.spacing_m, params.target)
    kept: dict[int, Slot] = {}
    refused: dict[int, str] = {}
    for s, j in zip(sysids, snap(ends, fit.slots)):
        path = paths[s]
        end = _slot(path[-1])
        if j is None:
            refused[s] = f"its mission ends at ({end[0]:.1f}, {end[1]:.1f}), no slot of the formation: not ours"
            continue
        here, seq = where.get(s, (end, len(path)))
        ahead = path[min(max(seq, 1) - 1, len(path) - 1):]
        problems = safety.check_plan(np.vstack([here, ahead]), zones, params.geofence)
        if problems:
            refused[s] = f"its mission fails the safety checks: {'; '.join(problems)}"
            continue
        kept[s] = _slot(fit.slots[j])
    return kept, refused, (None if fit.configured else fit.target)


# ---- after a restart: vehicles with no slot ------------------------------------------
def free_goals(taken: dict[int, Slot], others: dict[int, Slot], params: ControlParams) -> dict[int, Slot]:
    """Slots for ``others`` (sysid -> position, m) in the formation whose slots ``taken``
    already holds: its heading is the one on the grid that fits the taken slots best; the
    free slots go to the others by the least total distance. Without taken slots: the
    formation facing the target from the others' centroid (as a first plan does)."""
    if not others:
        return {}
    n = len(taken) + len(others)
    target = np.array(params.target, dtype=float)
    pos = np.array(list(others.values()), dtype=float)
    if taken:
        _, offs = heading_grid(n, params.formation, params.spacing_m)
        # per heading: each held slot's distance to its nearest slot of that formation, summed (m)
        misfit = _nearest(np.array(list(taken.values()), dtype=float), target + offs).sum(axis=1)
        slots = target + offs[int(np.argmin(misfit))]
    else:
        slots = facing(pos, target, n, params.formation, params.spacing_m)
    open_slots = slots[_untaken(slots, taken.values())]
    perm = assign_slots(pos, target, open_slots) if len(open_slots) == len(pos) else None
    out: dict[int, Slot] = {}
    for i, sysid in enumerate(others):
        j = int(perm[i]) if perm is not None else int(np.argmin(np.linalg.norm(open_slots - pos[i], axis=1)))
        out[sysid] = _slot(open_slots[j])
    return out


def _untaken(slots: Array, taken: Iterable[Slot]) -> NDArray[np.bool_]:
    """Which of ``slots`` (n, 2) no taken slot claims (each claims its nearest still free)."""
    free = np.ones(len(slots), dtype=bool)
    for g in taken:
        d = np.where(free, np.linalg.norm(slots - np.asarray(g, dtype=float), axis=1), np.inf)
        free[int(np.argmin(d))] = False
    return free
