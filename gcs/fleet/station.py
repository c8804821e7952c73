"""The station: every decision the GCS makes between its links and its control tick, sans-IO.

The service (``gcs.app.service``) is an adapter: it reads the wall clock, moves frames
and runs the tick; everything it used to decide itself lives here, as one machine in
the fleet's shape (``handle_frame``/``handle_message(sysid, msg, now)``,
``handle_timer(now)``, ``next_timer()``, ``poll_events()``; each returns the messages to
send, ``[(sysid, msg)]``). It holds the fleet's per-vehicle machines and feeds each
message to them in turn: the swarm state (``gcs.fleet.swarm``), the heartbeat
supervisor, the take-off (``gcs.fleet.takeoff``), the uploader, the mode keeper
(``gcs.fleet.modes``) and the takeover after a restart (``gcs.fleet.takeover``).

Around the tick (``Controller.tick``, which the service may run on a worker thread):
``tick_input`` says whether the swarm is ready for its first plan (all vehicles heard
are up, or the discovery time is over; missions read back by a restarted GCS are flown
on instead of a first plan), ``apply`` starts the uploads a decision asks for (none while
held, none to a vehicle that restarted or landed since the tick began: those are planned
again later), and ``between_ticks`` gives restarted and orphaned vehicles fresh paths.
Each upload's mission is one ``gcs.fleet.plan.MissionPlan``. The timer also guides: a
repositioned vehicle near its waypoint is sent on to the next while its upload runs, and
one idle in GUIDED or LOITER with our mission on board, not arrived, is told AUTO (never
while held: the hold is the mode keeper's). Times are wall seconds (``now``) except ``t``,
vehicle seconds (the swarm's clock, which the tick follows).
"""
from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

from gcs.control.controller import ControlParams, Controller, Decision, VehicleView
from gcs.fleet.autopilot import ARDUCOPTER, Autopilot
from gcs.fleet.events import PlanSent, SwarmStarted
from gcs.fleet.machine import Out
from gcs.fleet.modes import ModeKeeper
from gcs.fleet.plan import MissionPlan
from gcs.fleet.speed import SpeedKeeper
from gcs.fleet.swarm import Swarm
from gcs.fleet.takeoff import Flight
from gcs.fleet.takeover import Takeover
from gcs.fleet.uploader import Uploader
from gcs.protocol.heartbeat import HeartbeatSupervisor, VehicleFound, VehicleLost
from gcs.protocol.rtt import RttEstimator
from models.world.geo import Home

# A repositioned vehicle this near its waypoint is sent on to the next (m).
GUIDED_NEXT_M = 3.0
# Wall seconds a vehicle may idle in GUIDED with our mission on board before it is told AUTO.
GUIDED_IDLE_S = 1.0


# With ``vehicles`` unset, the first plan waits at most this many discovery times for every
# vehicle heard to settle; then it goes without those that did not (alerted; a late one gets a free slot).
SETTLE_DEADLINE_X = 10.0


@dataclass(frozen=True)
class StationSettings:
    """What the station needs from the config, as plain values."""

    home: Home
    alt_m: float  # flight altitude above home (m), of the lowest layer
    altitude_layers: int = 1  # vehicles fly in this many layers by sysid (``alt_of``)
    layer_m: float = 0.0  # m between two layers
    source_system: int = 255
    telemetry_hz: float = 10.0
    heartbeat_timeout_s: float = 3.0  # wall s of silence before a vehicle is lost
    discovery_s: float = 3.0  # wall s to wait for vehicles when ``vehicles`` is not given
    vehicles: int | None = None  # vehicles to wait for before the first plan
    swarm_size: int | None = None  # vehicles in the whole formation (one part of a larger swarm)
    comm_range_m: float = 20.0
    p_tau: float = 0.5
    k: float = 1.0
    speed_mps: float = 5.0  # the planned cruise (m/s), which every vehicle is told (gcs.fleet.speed)
    command_speed: bool = True  # False: never send DO_CHANGE_SPEED (the vehicles' own cruise is measured)

    def alt_of(self, sysid: int) -> float:
        """Vehicle ``sysid``'s flight altitude above home (m): its layer, by sysid, so every part of a
        larger swarm (``swarm_size``) gives a vehicle the same one. Paths that meet in the plane (lanes
        converging on their slots, a re-plan across a neighbour's track) pass ``layer_m`` apart in height:
        at one altitude two vehicles came within 0.05-3.6 m in every flight of a sweep (docs/PATHS.md,
        ninth pass)."""
        return self.alt_m + self.layer_m * ((int(sysid) - 1) % max(self.altitude_layers, 1))


class Station:
    """The fleet's machines and the decisions around the control tick."""

    def __init__(self, settings: StationSettings, params: ControlParams, estimator: Any = None,
                 log: Callable[[str], None] | None = None, autopilot: Autopilot = ARDUCOPTER) -> None:
        s = self.settings = settings
        self.log = log or (lambda line: None)
        self.home = s.home
        lq = self.link_quality
        self.swarm = Swarm(s.home, s.comm_range_m, s.p_tau, s.k, own=(s.source_system, 190))
        self.modes = ModeKeeper(autopilot, s.source_system, link_quality=lq, kind_of=self.autopilot_kind)
        self.flight = Flight(s.alt_m, s.telemetry_hz, s.source_system, link_quality=lq, modes=self.modes, alt_of=s.alt_of)
        self.speeds = SpeedKeeper(s.speed_mps, self.modes.autopilot_of, (s.source_system, 190), lq, s.command_speed,
                                  asked_mode=self.modes.asked.get)
        self.uploader = Uploader(s.source_system, link_quality=lq, modes=self.modes, ground_amsl=self.ground_amsl,
                                 speed_of=self.speeds.told_speed)
        self.supervisor = HeartbeatSupervisor(timeout_s=s.heartbeat_timeout_s, own_system=s.source_system)
        self.controller = Controller(params, estimator, held=self.modes.is_held)
        self.takeover = Takeover(s.home, self.swarm, self.flight, self.uploader, self.controller,
                                 lambda line: self.log(line), s.source_system, lq, s.swarm_size, self.modes)
        self.downloads = self.takeover.downloads
        self.started = False
        self.first_seen_wall: float | None = None
        self.wait_alert: str | None = None  # the first plan still waits for ``vehicles`` past the deadline
        # the controller's slots and arrivals as of the last tick, for the I/O thread
        self.slots: dict[int, tuple[float, float]] = {}
        self.reached: frozenset[int] = frozenset()
        self._idle_since: dict[int, float] = {}
        self._tick_start = False
        self._out: Out = []
        self._events: list[Any] = []

    # ---- the machine ------------------------------------------------------------------
    def handle_frame(self, link: str, msg: Any, now: float) -> Out:
        """One decoded message heard on ``link``: to its vehicle (found on its first heartbeat)."""
        new = msg.get_srcSystem() not in self.swarm.vehicles
        v = self.swarm.handle(msg, link, now)
        if v is None:
            return []
        out: Out = []
        if new:
            self.first_seen_wall = self.first_seen_wall or now
            self.log(f"found vehicle {v.sysid} on {link}")
            out += self.flight.add(v.sysid, now, v.comp_id)
        return out + (self.handle_message(v.sysid, msg, now) if link == v.primary else [])

    def handle_message(self, sysid: int, msg: Any, now: float) -> Out:
        """A message of vehicle ``sysid`` (heard on its primary link) through every machine."""
        v = self.swarm.vehicles[sysid]
        kind = msg.get_type()
        if kind == "HEARTBEAT":
            self.supervisor.handle_message(msg, now)
            self._on_supervisor(self.supervisor.poll_events())
        out = self.flight.handle_message(sysid, msg, now) + self.uploader.handle_message(sysid, msg, now)
        out += self.modes.handle_message(sysid, msg, now)  # ACKs of the operator's mode commands
        out += self.speeds.handle_message(sysid, v.comp_id, msg, now, v.t_s, v.armed)
        out += self.takeover.on_message(v, msg, now, self.started)
        if kind == "GLOBAL_POSITION_INT":
            self.flight.update(sysid, v.airborne_alt_m, v.armed)
        return out

    def handle_timer(self, now: float) -> Out:
        """Protocol timers, supervision, guiding and the hold; call each loop pass."""
        out, self._out = self._out, []
        out += self.flight.handle_timer(now) + self.uploader.handle_timer(now) + self.downloads.handle_timer(now)
        out += self.modes.handle_timer(now) + self.speeds.handle_timer(now)
        self.supervisor.handle_timer(now)
        self._on_supervisor(self.supervisor.poll_events())
        for v in self.swarm.vehicles.values():
            v.failover(now, self.settings.heartbeat_timeout_s / 2)
        out += self._guide(now)
        vs = self.swarm.vehicles
        return out + self.modes.keep_held(now, [(s, vs[s].comp_id, vs[s].custom_mode) for s in self.flying()])

    def next_timer(self) -> float | None:
        """Wall time of the earliest timer of any machine. Guiding and the idle rescue follow
        the telemetry; the service's loop passes often enough for them (``max_wait_s``)."""
        times = [self.flight.next_timer(), self.uploader.next_timer(), self.downloads.next_timer(),
                 self.modes.next_timer(), self.supervisor.next_timer(), self.speeds.next_timer()]
        return min((t for t in times if t is not None), default=None)

    def poll_events(self) -> list[Any]:
        """``gcs.fleet.events`` since the last call: the station's and every machine's."""
        out, self._events = self._events, []
        return (out + self.flight.poll_events() + self.uploader.poll_events() + self.modes.poll_events()
                + self.downloads.poll_events() + self.speeds.poll_events())

    # ---- around the tick ----------------------------------------------------------------
    def tick_input(self, t: float, now: float) -> tuple[list[VehicleView], bool, bool]:
        """The tick's vehicles, whether it may make the first plan, and whether it needs a
        snapshot (the swarm has started, or starts now). Missions read back are adopted here."""
        views = self.views()
        start = self._ready_to_start(now)
        if start and self.downloads.results:
            was_held = self.modes.held
            if self.takeover.adopt(t, now):
                start = False  # the missions read back are flown on: no first plan over them
                self._started(t)
            if self.modes.held and not was_held:  # vehicles found in LOITER: the hold goes on
                self._out += self.uploader.on_hold(now)
        self._tick_start = start
        return views, start, self.started or start

    def apply(self, t: float, now: float, d: Decision, decided_at: float | None = None) -> Out:
        """Act on a tick's decision: start its uploads (``decided_at``: wall s the tick began,
        from which each upload's reaction time is measured; default ``now``)."""
        decided_at = now if decided_at is None else decided_at
        if self._tick_start and not self.started and d.uploads:
            self._started(t)
            self.log(f"t={t:.1f}s: first plan for {len(d.uploads)} vehicles")
        out: Out = []
        if d.speed is not None:  # a caution began, changed or ended: the vehicles in the air are told (speeds)
            vs = self.swarm.vehicles
            out += self.speeds.set_target(d.speed.speed_mps, now, d.speed.reason.split(":")[0],
                                          [(s, vs[s].comp_id, vs[s].t_s) for s in self.flying()], d.speed.per_vehicle)
        for req in d.uploads:
            if self.modes.held or not self.flight.ready(req.sysid):
                # held since the tick began, or restarted/landed meanwhile: planned again later
                self.controller.mark_unsent(req.sysid, req.reason)
                continue
            out += self.start_upload(req.sysid, req.waypoints, req.version, req.reason, t, now, req.urgent,
                                     decided_at)
        self._snapshot_controller()
        return out

    def between_ticks(self, t: float, now: float) -> Out:
        """Restarted and orphaned vehicles' fresh paths (call while no tick runs)."""
        if not self.takeover.due(self.started):
            return []
        out: Out = []
        for sysid, wps, version in self.takeover.between_ticks(t, self.started):
            if self.modes.held:  # planned once the operator resumes
                self.controller.mark_unsent(sysid, "fresh")
            else:
                out += self.start_upload(sysid, wps, version, "fresh", t, now)
        out += self.takeover.holds_out(now)  # no safe fresh path: LOITER (issue 13)
        self._snapshot_controller()
        return out

    def start_upload(self, sysid: int, wps: list[tuple[float, float]], version: int, reason: str, t: float,
                     now: float, urgent: bool = False, decided_at: float | None = None) -> Out:
        """Upload ``wps`` (local m) as mission ``version`` (urgent: reposition first)."""
        v = self.swarm.vehicles.get(sysid)
        if v is None:
            return []
        plan = MissionPlan.of(self.home, self.settings.alt_of(sysid), wps, version)
        in_flight = self.uploader.active_version(sysid) > 0
        out = self.uploader.upload(sysid, plan, in_flight, now, v.comp_id, urgent=urgent, decided_at=decided_at)
        self._events.append(PlanSent(sysid, t, plan.waypoints, reason))
        return out

    def finished(self) -> bool:
        """Every vehicle has arrived at its slot or is lost (after the first plan)."""
        if not self.started:
            return False
        return all(s in self.reached or v.lost for s, v in self.swarm.vehicles.items() if v.conflict is None)

    # ---- views --------------------------------------------------------------------------
    def views(self) -> list[VehicleView]:
        out = []
        for sysid, v in sorted(self.swarm.vehicles.items()):
            if v.fix is None or v.conflict is not None:
                continue
            up = self.uploader
            seq = self.modes.autopilot_of(sysid).as_home_first(v.mission_seq)  # the controller's numbering
            out.append(VehicleView(sysid, v.fix.x, v.fix.y, self.flight.ready(sysid), seq, v.lost,
                                   up.active_version(sysid), v.p, up.busy(sysid), up.guided_index(sysid), v.loss_trend))
        return out

    def flying(self) -> list[int]:
        """Sysids of vehicles in the air and not lost."""
        return [s for s, v in sorted(self.swarm.vehicles.items())
                if not v.lost and v.conflict is None and v.fix is not None and self.flight.ready(s)]

    def alerts(self) -> list[str]:
        """Vehicles' conflicts and landings, failed take-offs, failed mode commands."""
        return (self.swarm.alerts() + self.flight.alerts + self.modes.alerts() + list(self.speeds.alerts)
                + ([self.wait_alert] if self.wait_alert else []))

    def autopilot_kind(self, sysid: int) -> int | None:
        """The MAV_AUTOPILOT_* a vehicle's HEARTBEAT names (None: not heard): its personality."""
        v = self.swarm.vehicles.get(sysid)
        return v.autopilot_kind if v is not None else None

    def ground_amsl(self, sysid: int) -> float:
        """Home's AMSL altitude under a vehicle (m; its position reports' alt - relative_alt)."""
        v = self.swarm.vehicles.get(sysid)
        return v.ground_amsl_m if v is not None and v.ground_amsl_m is not None else 0.0

    def link_quality(self, sysid: int) -> tuple[RttEstimator | float, float]:
        """(round-trip estimator, loss share) of a vehicle's link: every command and transfer
        to it is paced by the estimator, which those requests' answers feed."""
        v = self.swarm.vehicles.get(sysid)
        if v is None:
            return 0.1, 0.0
        return v.rtt, max(v.link_loss, v.p)

    # ---- internals ----------------------------------------------------------------------
    def _started(self, t: float) -> None:
        self.started = True
        self._events.append(SwarmStarted(t, dict(self.controller.goals)))
        self._snapshot_controller()

    def _snapshot_controller(self) -> None:
        """Copy the controller's slots and arrivals for the I/O thread (call while no tick runs)."""
        self.slots = dict(self.controller.goals)
        self.reached = frozenset(self.controller.arrived)

    def _ready_to_start(self, now: float) -> bool:
        if self.started or self.downloads.pending:
            return False
        vs = [v for v in self.swarm.vehicles.values() if v.conflict is None]
        ready = [v for v in vs if self.flight.ready(v.sysid)]
        settled = [v for v in vs if self.flight.ready(v.sysid) or v.lost or self.flight.phase(v.sysid) == "failed"]
        self._note_wait(now, len(vs), len(settled))
        if not ready:
            return False
        waited = self.first_seen_wall is not None and now - self.first_seen_wall >= self.settings.discovery_s
        if self.downloads.results and waited and len(settled) == len(vs):
            return True  # missions read back fly on: no waiting for a vehicle that may never answer
        if self.settings.vehicles is not None:
            return len(settled) >= self.settings.vehicles
        if waited and len(settled) < len(vs) and now - self.first_seen_wall >= SETTLE_DEADLINE_X * self.settings.discovery_s:
            for v in vs:  # issue 13: one vehicle that never settles must not keep the swarm waiting
                if v not in settled:
                    v.alert(f"vehicle {v.sysid} did not settle (no position, or not up) within "
                            f"{SETTLE_DEADLINE_X * self.settings.discovery_s:g} s of discovery: planned without it")
            return True
        return waited and len(settled) == len(vs)

    def _note_wait(self, now: float, heard: int, settled: int) -> None:
        """Issue 18: a swarm whose ``vehicles`` never all come up got no plan and no word."""
        deadline_s = SETTLE_DEADLINE_X * self.settings.discovery_s
        want = self.settings.vehicles
        if (want is not None and settled < want and self.first_seen_wall is not None and self.wait_alert is None
                and now - self.first_seen_wall >= deadline_s):
            self.wait_alert = (f"no plan yet: {settled} of {want} vehicles up {deadline_s:g} s after the first was "
                               f"heard ({heard} heard); the first plan waits for all {want}")

    def _guide(self, now: float) -> Out:
        """Repositioned vehicles whose uploads still run: on to the next waypoint once at one;
        and a vehicle idle in GUIDED or LOITER with our mission on board, not arrived, is told
        to fly it (AUTO). Nothing while the operator holds the swarm."""
        if self.modes.held:
            self._idle_since.clear()
            return []
        out: Out = []
        up = self.uploader
        for sysid, v in self.swarm.vehicles.items():
            if v.fix is None or v.lost:
                continue
            ap = self.modes.autopilot_of(sysid)
            wp = up.guided_waypoint(sysid)
            if wp is not None and math.dist((v.fix.x, v.fix.y), wp) <= GUIDED_NEXT_M:
                out += up.step_guided(sysid, now)
            idle = (self.started and ap.idles(v.custom_mode) and not up.busy(sysid) and up.active_version(sysid) > 0
                    and sysid not in self.reached and not self.modes.pending(sysid))
            since = self._idle_since.setdefault(sysid, now) if idle else self._idle_since.pop(sysid, None)
            if idle and self.takeover.may_resume(sysid, now) and since is not None and now - since >= GUIDED_IDLE_S:
                self._idle_since.pop(sysid, None)
                out += up.resume_auto(sysid, now)
        return out

    def _on_supervisor(self, events: list[Any]) -> None:
        for ev in events:
            v = self.swarm.vehicles.get(ev.sysid)
            if v is None:
                continue
            if isinstance(ev, VehicleLost):
                v.lost = True
                self.log(f"vehicle {v.sysid} lost (silent)")
            elif isinstance(ev, VehicleFound) and v.lost:
                v.lost = False
                self.log(f"vehicle {v.sysid} found again")
