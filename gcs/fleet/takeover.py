"""Taking over a flight in progress: missions read back, vehicles that restarted.

A GCS killed and started again mid-mission finds its vehicles armed and airborne, in
AUTO or GUIDED, each flying the mission the old GCS gave it. Planning them from scratch
would send a new initial plan over those missions; instead the service reads each one
back (``gcs.fleet.readback``: the MAVLink mission download, one per vehicle) before the
first plan, turns the items back into the controller's local-frame path
(``gcs.fleet.plan.MissionPlan.from_items``: item 0 is home, the waypoints follow, the
last is the vehicle's formation slot) and ``adopt`` s them (``Controller.adopt``): the
controller's goals, paths and versions and the uploader's active mission are set as if this GCS had
uploaded them, so the next ticks re-plan against the fresh estimate as usual. A vehicle
whose download failed, or that has no usable mission, gets a slot of the formation the
others fly to (``gcs.control.slots.free_goals``) and a fresh path (``fresh_path``).

A vehicle that restarted (its process or autopilot rebooted: on the ground, disarmed,
its mission gone) is taken off again by the service and given a fresh path to the slot
it had. Vehicles found in LOITER keep the swarm held (``ModeKeeper.hold``: no AUTO until an
operator resumes). A fresh path passes the controller's safety check
(``gcs.control.safety.check_plan``, from where the vehicle is, against the zones and the
geofence) before it is handed out, as every plan the controller makes does; when it
fails the vehicle is told to hold where it is (LOITER), an alert says why, and the
controller plans it again (issue 13: a straight leg through two zones was once sent).
Which modes mean what is the autopilot personality's
(``gcs.fleet.autopilot``). No I/O here; times are wall seconds (``now``), positions local
metres; the controller is told what was found through its methods, between ticks.
"""
from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import replace
from typing import TYPE_CHECKING, Any

import numpy as np
from numpy.typing import NDArray

from gcs.fleet.one_command import LinkQuality
from gcs.fleet.machine import Out
from gcs.control import planner, safety, slots
from gcs.fleet.modes import ModeKeeper
from gcs.fleet.readback import Adopted, Downloads, adopt
from models.world.geo import Home

if TYPE_CHECKING:
    from gcs.control.controller import ControlParams, Controller
    from gcs.fleet.uploader import Uploader

Array = NDArray[np.float64]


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


# A vehicle that flew and now reports this little altitude, disarmed, is on the ground (m).
GROUND_ALT_M = 1.0
# After a restarted GCS took over, a vehicle the old one had sent off its mission (GUIDED)
# is not sent back onto it before the new estimate has had this long to judge it (s, wall).
ADOPTED_GUIDED_IDLE_S = 3.0


class Takeover:
    """The service's side of restarts, on its I/O thread: reading missions back before the
    first plan, adopting them, restarted vehicles, fresh paths. Holds the service's parts
    (``swarm``, ``flight``, ``uploader``, ``controller``, the mode keeper ``modes``); returns
    messages to send and missions to upload, and tells the controller what it found only
    in ``adopt`` and ``between_ticks`` (which the station calls while no tick runs)."""

    def __init__(self, home: Home, swarm: Any, flight: Any, uploader: Uploader, controller: Controller,
                 log: Callable[[str], None], own_system: int = 255, link_quality: LinkQuality
                 | None = None, swarm_size: int | None = None, modes: ModeKeeper | None = None) -> None:
        self.home, self.swarm, self.flight, self.uploader, self.controller = home, swarm, flight, uploader, controller
        self.modes = modes or uploader.modes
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
        self._unsafe: dict[int, int] = {}  # sysid -> comp: no safe fresh path, to be held (LOITER)

    def on_message(self, v: Any, msg: Any, now: float, started: bool) -> Out:
        """After the service handled one message of ``v``: downloads, restarts."""
        out = self.downloads.handle_message(v.sysid, msg, now)
        if msg.get_type() == "GLOBAL_POSITION_INT":
            out += self._check_restart(v, now)
        ap = self.modes.autopilot_of(v.sysid)
        if not started and v.sysid not in self.downloads.tried and self.flight.found_airborne(v.sysid) \
                and (ap.flies_a_mission(v.custom_mode) or ap.holds(v.custom_mode)):
            self.log(f"vehicle {v.sysid} found flying ({v.mode}): reading its mission back")
            if ap.holds(v.custom_mode):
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
        adopt(ctl, self.uploader, good, {s: v.comp_id for s, v in self.swarm.vehicles.items()}, target)
        self.recovered, self.adopted_wall = good, now
        self.log(f"t={t:.1f}s: downloaded {len(good)} missions (vehicles {sorted(good)}), flying them on")
        return True

    def _where(self, sysids: Any) -> dict[int, tuple[tuple[float, float], int]]:
        """Where each vehicle is (m) and which mission item it flies."""
        vs = self.swarm.vehicles
        return {s: (vs[s].position(), self.modes.autopilot_of(s).as_home_first(vs[s].mission_seq)) for s in sysids if s in vs and vs[s].fix is not None}

    def _formation_size(self, adopted: int) -> int:
        """Slots in the formation the old GCS made: the whole swarm's."""
        if self.swarm_size is not None:
            return self.swarm_size
        return max(adopted, sum(1 for v in self.swarm.vehicles.values() if v.conflict is None))

    def _keep_hold(self, t: float) -> None:
        """A GCS restarted during a hold: vehicles found in LOITER stay held."""
        found = sorted(s for s in self._found_held if s in self.swarm.vehicles)
        if found and self.modes.hold():
            self.log(f"t={t:.1f}s: vehicles {found} found in LOITER: the hold goes on, no missions or AUTO "
                     f"until an operator resumes")

    def may_resume(self, sysid: int, now: float) -> bool:
        """May a vehicle idle in GUIDED be sent back onto its mission (AUTO) now? Never
        during a hold."""
        if self.modes.held:
            return False
        return sysid not in self.recovered or now >= self.adopted_wall + ADOPTED_GUIDED_IDLE_S

    def _orphans(self, started: bool) -> list[int]:
        """Vehicles flying with no slot after the first plan (found late, say one a restarted
        GCS did not hear in time, or whose download failed): they get a free slot."""
        ctl = self.controller
        if not started or self.swarm_size is not None or len(ctl.goals) >= len(self.swarm.vehicles):
            return []
        return [v.sysid for v in self.swarm.live() if v.sysid not in ctl.goals and self.flight.ready(v.sysid)]

    def _hold_unsafe(self, v: Any, t: float, problems: list[str]) -> None:
        """No safe fresh path for ``v``: it holds where it is, the controller plans it again."""
        self.controller.mark_unsent(v.sysid, "fresh")
        self._unsafe[v.sysid] = v.comp_id
        v.alert(f"vehicle {v.sysid}: fresh plan to its slot not sent: {'; '.join(problems)}: holding where it is (LOITER)")
        self.log(f"t={t:.1f}s: vehicle {v.sysid}: no safe fresh plan ({problems[0]}): LOITER")

    def holds_out(self, now: float) -> Out:
        """LOITER for the vehicles ``between_ticks`` found no safe path for (once each)."""
        unsafe, self._unsafe = self._unsafe, {}
        return [m for s, comp in sorted(unsafe.items()) for m in self.modes.set_mode(s, comp, self.modes.autopilot.loiter, now)]

    def due(self, started: bool) -> bool:
        """Is there anything for ``between_ticks`` to do?"""
        return bool(self._restarted or (self._fresh and not self.modes.held) or self._orphans(started))

    def between_ticks(self, t: float, started: bool) -> list[tuple[int, list[tuple[float, float]], int]]:
        """Restarted vehicles' state reset, slots for orphans, and the fresh paths of the
        vehicles that need one and are ready: ``(sysid, waypoints, version)`` to upload
        (none during a hold: they wait for the resume)."""
        ctl = self.controller
        self._fresh |= ctl.forget(self._restarted)
        self._restarted.clear()
        orphans = {s: self.swarm.vehicles[s].position() for s in self._orphans(started)}
        if orphans:
            goals = slots.free_goals(dict(ctl.goals), orphans, ctl.params)
            ctl.give_slots(goals)
            self._fresh.update(goals)
            self.log(f"t={t:.1f}s: free slots for vehicles {sorted(goals)}, which had none")
        out: list[tuple[int, list[tuple[float, float]], int]] = []
        for s in sorted(self._fresh) if not self.modes.held else []:
            v, goal = self.swarm.vehicles.get(s), ctl.goals.get(s)
            if goal is None:
                self._fresh.discard(s)
                continue
            if v is None or v.fix is None or v.lost or not self.flight.ready(s) or self.uploader.busy(s):
                continue
            path = fresh_path((v.fix.x, v.fix.y), goal, ctl.threat_zones(), ctl.params)
            self._fresh.discard(s)
            problems = safety.check_plan(np.vstack([(v.fix.x, v.fix.y), path]), ctl.threat_zones(), ctl.params.geofence)
            if problems:
                self._hold_unsafe(v, t, problems)
                continue
            version = ctl.new_path(s, path)
            self.log(f"t={t:.1f}s: vehicle {s}: fresh plan to its slot ({len(path)} waypoints)")
            out.append((s, [(float(x), float(y)) for x, y in path], version))
        return out
