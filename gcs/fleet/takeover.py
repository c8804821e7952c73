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
from dataclasses import dataclass, replace
from typing import TYPE_CHECKING, Any

import numpy as np
from numpy.typing import NDArray

from gcs.control import planner, slots
from gcs.fleet.takeoff import COPTER_AUTO, COPTER_GUIDED, COPTER_LOITER
from gcs.protocol.mission import DownloadCompleted, DownloadFailed, MissionDownload, MissionItem, TransferTimeouts
from gcs.protocol.mission_types import DIALECT as M
from gcs.protocol.mission_types import GLOBAL_FRAMES
from models.world.geo import Home

if TYPE_CHECKING:
    from gcs.control.controller import ControlParams, Controller
    from gcs.fleet.uploader import Uploader

Array = NDArray[np.float64]
Out = list[tuple[int, Any]]

# ArduCopter custom modes in which a vehicle follows what a GCS gave it...
MISSION_MODES = frozenset({COPTER_AUTO, COPTER_GUIDED})
# ... and in which one waits, mission on board: an operator's hold (gcs.app.orders).
HOLD_MODES = frozenset({COPTER_LOITER})


def flies_a_mission(custom_mode: int) -> bool:
    """Is a vehicle in this (ArduCopter) mode following a GCS's mission or commands?"""
    return custom_mode in MISSION_MODES


def holds(custom_mode: int) -> bool:
    """Is a vehicle in this (ArduCopter) mode held (LOITER), its mission waiting?"""
    return custom_mode in HOLD_MODES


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
    when there is none, or an item is no waypoint of ours (another GCS's mission, or a
    waypoint at lat/lon 0, 0: an unset position)."""
    pts = []
    for it in items[1:]:
        if it.command != M.MAV_CMD_NAV_WAYPOINT or it.frame not in GLOBAL_FRAMES or (it.x == 0 and it.y == 0):
            return None
        x, y = home.to_local(it.x / 1e7, it.y / 1e7)
        if not (math.isfinite(x) and math.isfinite(y)):
            return None
        pts.append((x, y))
    return np.array(pts, dtype=float).reshape(-1, 2) if pts else None


class Downloads:
    """Mission downloads from many vehicles at once (the shape of ``gcs.fleet.uploader``)."""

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


# A vehicle that flew and now reports this little altitude, disarmed, is on the ground (m).
GROUND_ALT_M = 1.0
# After a restarted GCS took over, a vehicle the old one had sent off its mission (GUIDED)
# is not sent back onto it before the new estimate has had this long to judge it (s, wall).
ADOPTED_GUIDED_IDLE_S = 3.0


class Takeover:
    """The service's side of restarts, on its I/O thread: reading missions back before the
    first plan, adopting them, restarted vehicles, fresh paths. Holds the service's parts
    (``swarm``, ``flight``, ``uploader``, ``controller``); returns messages to send and
    missions to upload, and touches the controller only in ``adopt`` and ``between_ticks``
    (which the service calls while no tick runs)."""

    def __init__(self, home: Home, swarm: Any, flight: Any, uploader: Uploader, controller: Controller,
                 log: Callable[[str], None], own_system: int = 255, link_quality: Callable[[int], tuple[float, float]]
                 | None = None, swarm_size: int | None = None) -> None:
        self.home, self.swarm, self.flight, self.uploader, self.controller = home, swarm, flight, uploader, controller
        self.log = log
        self.swarm_size = swarm_size
        self.downloads = Downloads(own_system, link_quality=link_quality)
        self.recovered: dict[int, Adopted] = {}  # missions read back and flown on
        self.restarts: dict[int, int] = {}  # vehicle restarts seen mid-mission, by sysid
        self.adopted_wall = -math.inf  # when the missions read back were taken over (wall s)
        self._reboots: dict[int, int] = {}  # Vehicle.reboots already acted on
        self._restarted: set[int] = set()  # whose controller state is reset between ticks
        self._fresh: set[int] = set()  # to be given a fresh path to their slot once ready
        self._found_held: set[int] = set()  # found airborne in LOITER (an operator's hold)
        self._landed: set[int] = set()  # found on the ground with no restart: alerted, left there

    def on_message(self, v: Any, msg: Any, now: float, started: bool) -> Out:
        """After the service handled one message of ``v``: downloads, restarts."""
        out = self.downloads.handle_message(v.sysid, msg, now)
        if msg.get_type() == "GLOBAL_POSITION_INT":
            out += self._check_restart(v, now)
        if not started and v.sysid not in self.downloads.tried and self.flight.found_airborne(v.sysid) \
                and (flies_a_mission(v.custom_mode) or holds(v.custom_mode)):
            self.log(f"vehicle {v.sysid} found flying ({v.mode}): reading its mission back")
            if holds(v.custom_mode):
                self._found_held.add(v.sysid)
            out += self.downloads.start(v.sysid, now, v.comp_id)
        return out

    def _check_restart(self, v: Any, now: float) -> Out:
        """A vehicle that restarted mid-mission (its boot clock went back): its take-off and
        missions start over, once per restart. One found disarmed on the ground after it
        flew, with no restart in its clock (an autopilot failsafe landed it), is alerted
        and left there: it is not the GCS's to take off again."""
        s = v.sysid
        if v.reboots > self._reboots.get(s, 0):
            self._reboots[s] = v.reboots
            self._forget_download(s)
            if self.flight.phase(s) == "waiting":
                return []  # taken on afresh already: nothing sent yet
            return self._restart(v, now)
        if s not in self._landed and not v.clock_in_doubt and self._on_the_ground(v):
            self._landed.add(s)
            v.alert(f"vehicle {s} is on the ground, disarmed, with no restart in its boot clock (a failsafe "
                    f"landing?): not taken off again")
            self.flight.reset(s)  # not ready: no missions for it; a restart takes it on afresh
            self.uploader.forget(s)
        return []

    def _on_the_ground(self, v: Any) -> bool:
        ctl = self.controller
        return (self.flight.ready(v.sysid) and not v.armed and v.airborne_alt_m < GROUND_ALT_M
                and v.sysid in ctl.goals and v.sysid not in ctl.arrived)

    def _restart(self, v: Any, now: float) -> Out:
        s = v.sysid
        self.restarts[s] = self.restarts.get(s, 0) + 1
        self._landed.discard(s)
        self.log(f"vehicle {s} restarted (its boot clock went back): taking off again, then a fresh plan to its slot")
        self.flight.reset(s)
        self.uploader.forget(s)
        self._restarted.add(s)
        return list(self.flight.add(s, now, v.comp_id))

    def _forget_download(self, s: int) -> None:
        """A restarted vehicle's mission is gone: what was read back of it is not adopted."""
        dl = self.downloads
        dl.running.pop(s, None)
        dl.results.pop(s, None)
        dl.reasons.pop(s, None)
        self.recovered.pop(s, None)
        self._found_held.discard(s)

    def adopt(self, t: float, now: float) -> bool:
        """Fly on the missions read back, their ends snapped to formation slots
        (``settle_slots``); False when there are none (plan from scratch). Tried once: the
        downloads' results are used up. Vehicles found in LOITER keep the hold (no AUTO
        until an operator resumes)."""
        good, bad = self.downloads.adoptable(self.home)
        self.downloads.results.clear()
        self.downloads.reasons.clear()
        ctl = self.controller
        slot_of, refused, target = slots.settle_slots({s: a.path for s, a in good.items()}, self._where(good),
                                                      self._formation_size(len(good)), ctl.params, ctl.threat_zones())
        good = {s: replace(good[s], goal=g) for s, g in slot_of.items()}
        bad.update(refused)
        for s, why in sorted(bad.items()):
            self.log(f"vehicle {s}: {why}: planned from scratch")
        self._keep_hold(t)
        if not good:
            return False
        if target is not None:
            self.log(f"t={t:.1f}s: the missions fly to ({target[0]:.1f}, {target[1]:.1f}), not the configured "
                     f"({ctl.params.target[0]:.1f}, {ctl.params.target[1]:.1f}): it is the formation target")
            ctl.params = replace(ctl.params, target=target)
        adopt(ctl, self.uploader, good, {s: v.comp_id for s, v in self.swarm.vehicles.items()})
        self.recovered, self.adopted_wall = good, now
        self.log(f"t={t:.1f}s: downloaded {len(good)} missions (vehicles {sorted(good)}), flying them on")
        return True

    def _where(self, sysids: Any) -> dict[int, tuple[tuple[float, float], int]]:
        """Where each vehicle is (m) and which mission item it flies."""
        vs = self.swarm.vehicles
        return {s: (vs[s].position(), vs[s].mission_seq) for s in sysids if s in vs and vs[s].fix is not None}

    def _formation_size(self, adopted: int) -> int:
        """Slots in the formation the old GCS made: the whole swarm's."""
        if self.swarm_size is not None:
            return self.swarm_size
        return max(adopted, sum(1 for v in self.swarm.vehicles.values() if v.conflict is None))

    def _keep_hold(self, t: float) -> None:
        """A GCS restarted during a hold: vehicles found in LOITER stay held."""
        found = sorted(s for s in self._found_held if s in self.swarm.vehicles)
        if found and not self.controller.held:
            self.controller.hold()
            self.log(f"t={t:.1f}s: vehicles {found} found in LOITER: the hold goes on, no missions or AUTO "
                     f"until an operator resumes")

    def may_resume(self, sysid: int, now: float) -> bool:
        """May a vehicle idle in GUIDED be sent back onto its mission (AUTO) now? Never
        during a hold."""
        if self.controller.held:
            return False
        return sysid not in self.recovered or now >= self.adopted_wall + ADOPTED_GUIDED_IDLE_S

    def _orphans(self, started: bool) -> list[int]:
        """Vehicles flying with no slot after the first plan (found late, say one a restarted
        GCS did not hear in time, or whose download failed): they get a free slot."""
        ctl = self.controller
        if not started or self.swarm_size is not None or len(ctl.goals) >= len(self.swarm.vehicles):
            return []
        return [v.sysid for v in self.swarm.live() if v.sysid not in ctl.goals and self.flight.ready(v.sysid)]

    def due(self, started: bool) -> bool:
        """Is there anything for ``between_ticks`` to do?"""
        return bool(self._restarted or (self._fresh and not self.controller.held) or self._orphans(started))

    def between_ticks(self, t: float, started: bool) -> list[tuple[int, list[tuple[float, float]], int]]:
        """Restarted vehicles' state reset, slots for orphans, and the fresh paths of the
        vehicles that need one and are ready: ``(sysid, waypoints, version)`` to upload
        (none during a hold: they wait for the resume)."""
        ctl = self.controller
        self._fresh |= reset_restarted(ctl, self._restarted)
        self._restarted.clear()
        orphans = {s: self.swarm.vehicles[s].position() for s in self._orphans(started)}
        if orphans:
            goals = slots.free_goals(dict(ctl.goals), orphans, ctl.params)
            ctl.goals.update(goals)
            self._fresh.update(goals)
            self.log(f"t={t:.1f}s: free slots for vehicles {sorted(goals)}, which had none")
        out: list[tuple[int, list[tuple[float, float]], int]] = []
        for s in sorted(self._fresh) if not ctl.held else []:
            v, goal = self.swarm.vehicles.get(s), ctl.goals.get(s)
            if goal is None:
                self._fresh.discard(s)
                continue
            if v is None or v.fix is None or v.lost or not self.flight.ready(s) or self.uploader.busy(s):
                continue
            path = fresh_path((v.fix.x, v.fix.y), goal, ctl.threat_zones(), ctl.params)
            version = ctl.versions.get(s, 0) + 1
            ctl.paths[s], ctl.versions[s] = path, version
            self._fresh.discard(s)
            self.log(f"t={t:.1f}s: vehicle {s}: fresh plan to its slot ({len(path)} waypoints)")
            out.append((s, [(float(x), float(y)) for x, y in path], version))
        return out
