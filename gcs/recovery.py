"""Taking over a flight in progress: missions read back, vehicles that restarted.

A GCS killed and started again mid-mission finds its vehicles armed and airborne, in
AUTO or GUIDED, each flying the mission the old GCS gave it. Planning them from scratch
would send a new initial plan over those missions; instead the service reads each one
back (the MAVLink mission download, ``Downloads``: one ``MissionDownload`` per vehicle,
timeouts sized from its link) before the first plan, turns the items back into the
controller's local-frame path (``items_to_path``: item 0 is home, the waypoints follow,
the last is the vehicle's formation slot) and ``adopt`` s them: the controller's goals,
paths and versions and the uploader's active mission are set as if this GCS had
uploaded them, so the next ticks re-plan against the fresh estimate as usual. A vehicle
whose download failed, or that has no usable mission, gets a slot of the formation the
others fly to (``free_goals``) and a fresh path (``fresh_path``).

A vehicle that restarted (its process or autopilot rebooted: on the ground, disarmed,
its mission gone) is taken off again by the service and given a fresh path to the slot
it had. No I/O here; times are wall seconds (``now``), positions local metres.
"""
from __future__ import annotations

import math
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from typing import TYPE_CHECKING, Any

import numpy as np
from numpy.typing import NDArray

from gcs import planner
from gcs.protocol.mission import DownloadCompleted, DownloadFailed, MissionDownload, MissionItem, TransferTimeouts
from gcs.protocol.mission_types import GLOBAL_FRAMES
from models import formation
from models.geo import Home

if TYPE_CHECKING:
    from gcs.controller import ControlParams, Controller
    from gcs.uploader import Uploader

Array = NDArray[np.float64]
Out = list[tuple[int, Any]]

# ArduCopter custom modes in which a vehicle follows what a GCS gave it.
COPTER_AUTO, COPTER_GUIDED = 3, 4
MISSION_MODES = frozenset({COPTER_AUTO, COPTER_GUIDED})
NAV_WAYPOINT = 16
# Headings tried when the formation's orientation is read back from adopted slots.
HEADING_STEPS = 720


def flies_a_mission(custom_mode: int) -> bool:
    """Is a vehicle in this (ArduCopter) mode following a GCS's mission or commands?"""
    return custom_mode in MISSION_MODES


@dataclass(frozen=True)
class Adopted:
    """A mission read back from a vehicle: its items, slot (m) and path (M, 2) (m)."""

    sysid: int
    items: tuple[MissionItem, ...]
    goal: tuple[float, float]
    path: Array


def items_to_path(items: Sequence[MissionItem], home: Home) -> Array | None:
    """The local-frame path (M, 2) of a mission as the GCS uploads it: item 0 is home and
    skipped, every global NAV_WAYPOINT after it a waypoint, the last one the slot. None
    when there is none, or an item is no waypoint of ours (another GCS's mission)."""
    pts = []
    for it in items[1:]:
        if it.command != NAV_WAYPOINT or it.frame not in GLOBAL_FRAMES:
            return None
        x, y = home.to_local(it.x / 1e7, it.y / 1e7)
        if not (math.isfinite(x) and math.isfinite(y)):
            return None
        pts.append((x, y))
    return np.array(pts, dtype=float).reshape(-1, 2) if pts else None


class Downloads:
    """Mission downloads from many vehicles at once (the shape of ``gcs.uploader``)."""

    def __init__(self, own_system: int = 255, own_component: int = 190,
                 link_quality: Callable[[int], tuple[float, float]] | None = None) -> None:
        self.own = (own_system, own_component)
        self.link_quality = link_quality or (lambda sysid: (0.1, 0.0))
        self.running: dict[int, MissionDownload] = {}
        self.results: dict[int, tuple[MissionItem, ...] | None] = {}  # None: failed
        self.reasons: dict[int, str] = {}  # why a download failed
        self.tried: set[int] = set()

    def start(self, sysid: int, now: float, comp: int = 1) -> Out:
        """Read ``sysid``'s mission (once per vehicle); returns the messages to send."""
        if sysid in self.tried:
            return []
        self.tried.add(sysid)
        dl = self.running[sysid] = MissionDownload(sysid, comp, *self.own,
                                                   timeouts=TransferTimeouts.from_link(*self.link_quality(sysid)))
        return [(sysid, m) for m in dl.start(now)] + self._collect(sysid)

    @property
    def pending(self) -> bool:
        return bool(self.running)

    def handle_message(self, sysid: int, msg: Any, now: float) -> Out:
        dl = self.running.get(sysid)
        if dl is None:
            return []
        return [(sysid, m) for m in dl.handle_message(msg, now)] + self._collect(sysid)

    def handle_timer(self, now: float) -> Out:
        out: Out = []
        for sysid, dl in list(self.running.items()):
            due = dl.next_timer()
            if due is not None and now >= due:
                out += [(sysid, m) for m in dl.handle_timer(now)] + self._collect(sysid)
        return out

    def next_timer(self) -> float | None:
        return min((t for dl in self.running.values() if (t := dl.next_timer()) is not None), default=None)

    def _collect(self, sysid: int) -> Out:
        for ev in self.running[sysid].poll_events():
            del self.running[sysid]
            if isinstance(ev, DownloadCompleted):
                self.results[sysid] = tuple(ev.items)
            elif isinstance(ev, DownloadFailed):
                self.results[sysid], self.reasons[sysid] = None, ev.reason
            break
        return []

    def adoptable(self, home: Home) -> tuple[dict[int, Adopted], dict[int, str]]:
        """The missions that can be flown on (by sysid), and why each other one cannot."""
        good: dict[int, Adopted] = {}
        bad: dict[int, str] = {}
        for sysid, items in sorted(self.results.items()):
            path = items_to_path(items, home) if items is not None else None
            if items is None:
                bad[sysid] = f"download failed: {self.reasons.get(sysid, '?')}"
            elif path is None:
                bad[sysid] = f"no mission of ours on board ({len(items)} items)"
            else:
                good[sysid] = Adopted(sysid, items, (float(path[-1, 0]), float(path[-1, 1])), path)
        return good, bad


def adopt(controller: Controller, uploader: Uploader, missions: dict[int, Adopted], comp: dict[int, int]) -> None:
    """Make read-back missions the controller's and the uploader's own (version 1 each):
    the vehicles fly on, and a later re-plan replaces them in flight. Call between ticks."""
    for sysid, a in missions.items():
        version = controller.versions.get(sysid, 0) + 1
        controller.goals[sysid] = a.goal
        controller.paths[sysid] = a.path.copy()
        controller.versions[sysid] = version
        uploader.adopt(sysid, list(a.items), version, comp.get(sysid, 1))


def free_goals(taken: dict[int, tuple[float, float]], others: dict[int, tuple[float, float]],
               params: ControlParams) -> dict[int, tuple[float, float]]:
    """Slots for ``others`` (sysid -> position, m) in the formation whose slots ``taken``
    already holds: its heading is the one that fits the taken slots best; the free slots
    go to the others by the least total distance. Without taken slots: the formation
    facing the target from the others' centroid (as a first plan does)."""
    if not others:
        return {}
    n = len(taken) + len(others)
    target = np.array(params.target, dtype=float)
    pos = np.array(list(others.values()), dtype=float)
    if taken:
        held = np.array(list(taken.values()), dtype=float)
        headings = np.linspace(0.0, 2 * math.pi, HEADING_STEPS, endpoint=False)
        fits = [_fit(target + formation.slots(n, params.formation, params.spacing_m, h), held) for h in headings]
        heading = float(headings[int(np.argmin(fits))])
    else:
        c = pos.mean(axis=0)
        heading = math.atan2(target[1] - c[1], target[0] - c[0])
    slots = target + formation.slots(n, params.formation, params.spacing_m, heading)
    free = np.ones(len(slots), dtype=bool)
    for g in (np.array(list(taken.values()), dtype=float) if taken else np.zeros((0, 2))):
        d = np.where(free, np.linalg.norm(slots - g, axis=1), np.inf)
        free[int(np.argmin(d))] = False
    open_slots = slots[free]
    perm = planner.assign_slots(pos, target, open_slots) if len(open_slots) == len(pos) else None
    out: dict[int, tuple[float, float]] = {}
    for i, sysid in enumerate(others):
        j = int(perm[i]) if perm is not None else int(np.argmin(np.linalg.norm(open_slots - pos[i], axis=1)))
        out[sysid] = (float(open_slots[j][0]), float(open_slots[j][1]))
    return out


def _fit(slots: Array, held: Array) -> float:
    """Sum of each held slot's distance to its nearest slot of a formation (m)."""
    return float(np.linalg.norm(held[:, None, :] - slots[None, :, :], axis=-1).min(axis=1).sum())


def fresh_path(here: tuple[float, float], goal: tuple[float, float], zones: list[Any],
               params: ControlParams) -> Array:
    """A path (M, 2) from ``here`` to ``goal`` around the controller's current zones (a
    straight leg when there are none, or the planner finds no way round)."""
    straight = np.array([goal], dtype=float)
    if not zones or not params.avoidance:
        return straight
    try:
        paths = planner.plan(np.array([here], dtype=float), straight, zones, params.comm_range_m,
                             clearance_m=params.plan_pad_m, arc_step_deg=params.arc_step_deg, move_unsafe_goals=True)
    except planner.PlanError:
        return straight
    return np.asarray(paths[0], dtype=float).reshape(-1, 2)


def reset_restarted(controller: Controller, sysids: set[int]) -> set[int]:
    """Forget what restarted vehicles were flying (arrival, path, re-plan times); returns
    those with a slot, which need a fresh path once airborne again. Call between ticks."""
    for s in sysids:
        controller.arrived.discard(s)
        controller.paths.pop(s, None)
        controller.replanned_at.pop(s, None)
    return {s for s in sysids if s in controller.goals}
