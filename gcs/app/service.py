"""The ground-control service: links + timers + the sans-IO cores + sinks, on one thread.

One loop (``Service.step``) waits on every link at once (``gcs.edge.link.Links``), feeds
each message to the swarm state and to the vehicle's running protocol machines (take-off
commands, mission transfers), fires their timers, sends what they return on the link the
vehicle is heard on, and runs the control tick. The tick (tracker + planner, tens of ms
on a loaded machine, more when the tracker reseeds) runs on one worker thread: its input
is taken on the I/O thread, its decision acted on there when it is done, and only the
controller's own state is touched meanwhile, so a mission transfer's round trips never
wait for it (at ``--speed 10`` a 100 ms stall is 5 m of flight per round trip). Clocks (DESIGN "Time"): protocol
timeouts and heartbeat supervision use the wall clock (``time.monotonic``); the control
loop runs at ``loop_hz`` in *vehicle* time (the swarm's newest ``time_boot_ms``), so
against a stub at ``--speed 10`` it ticks ten times as often in wall time, and reports
carry vehicle seconds. Sinks are called on this thread and must not block; one that
raises is counted and skipped, never allowed to stop the loop.

Restarts (``gcs.fleet.takeover``): a vehicle found flying a mission (armed, airborne, AUTO,
GUIDED or LOITER) before the first plan has its mission read back, and the missions read
back are flown on instead of a new first plan (a GCS restarted mid-mission; LOITER keeps
the swarm held). A vehicle whose boot clock went back (it restarted mid-mission) is taken
off again and given a fresh path to its slot; one found landed without a restart (an
autopilot failsafe) is alerted, not taken off. Whatever touches
the controller's state is done between ticks, never while one runs on the worker.
"""
from __future__ import annotations

import math
import sys
import threading
import time
from collections.abc import Callable, Sequence
from concurrent.futures import Future, ThreadPoolExecutor
from typing import Any

from gcs.app.config import GcsConfig, link_signing
from gcs.control.controller import ControlParams, Controller, Decision, VehicleView
from gcs.fleet.takeoff import COPTER_GUIDED, Flight
from gcs.edge.link import Link, Links
from gcs.protocol.heartbeat import HeartbeatSupervisor, VehicleFound, VehicleLost
from gcs.protocol.mission import MissionItem, waypoint
from gcs.protocol.mission_types import DIALECT as M
from gcs.fleet.takeover import Takeover
from gcs.app.report import GcsRecord
from gcs.edge.sink import PlanReport, Sink, StatusReport, VehicleReport
from gcs.fleet.swarm import Swarm
from gcs.fleet.uploader import Uploader
from gcs.fleet.vehicle import Vehicle
from models.world.geo import Home

# Telemetry goes to the sinks at most this often per vehicle (vehicle seconds).
TELEMETRY_PERIOD_S = 0.2
# The GCS heartbeat (MAVLink: 1 Hz); it is also what makes a udpout peer talk to us.
HEARTBEAT_PERIOD_S = 1.0
# Reaction distance added to every zone: a threatened vehicle gets a reposition command
# (fast retries) about one control tick plus this much wall time after the zone changed,
# a control period later at worst, and then needs about REACTION_TURN_S (vehicle s) to turn away.
REACTION_WALL_S = 0.1
REACTION_TURN_S = 0.5
# A repositioned vehicle this near its waypoint is sent on to the next (m).
GUIDED_NEXT_M = 3.0
# Wall seconds a vehicle may idle in GUIDED with our mission on board before it is told AUTO.
GUIDED_IDLE_S = 1.0
# ArduCopter modes a vehicle with our mission is left idle in (a late reposition, a hold
# lifted by a retarget that could not send it a new mission, a resume whose AUTO failed).
IDLE_MODES = (COPTER_GUIDED, 5)  # GUIDED, LOITER
# Acceptance radius of the final (formation slot) waypoint (m).
SLOT_ACCEPT_M = 1.0


def make_estimator(cfg: GcsConfig) -> Any:
    """The tracker the GCS flies with, warmed up: its first update loads torch and the GCN
    weights (seconds), which must not happen inside the loop while vehicles wait."""
    import numpy as np

    from models.estimator.snapshot import Snapshot
    from models.estimator.tracker import Tracker

    est = Tracker(p_tau=cfg.p_tau, k=cfg.k, comm_range_m=cfg.comm_range_m, max_jammers=cfg.max_jammers)
    pos = np.array([[0.0, 0.0], [10.0, 0.0], [0.0, 10.0]])
    est.update(Snapshot(pos, np.zeros_like(pos), np.array([0.01, 0.02, 0.0]), np.zeros(3),
                        cfg.comm_range_m, cfg.p_tau, cfg.k, 100, 0.0))
    est.reset()
    return est


class Service:
    """The GCS. ``open()``, then ``step()`` in a loop (or ``run()``), then ``close()``."""

    def __init__(self, cfg: GcsConfig, sinks: Sequence[Sink] = (), estimator: Any = None,
                 log: Callable[[str], None] | None = None, threaded: bool = True) -> None:
        self.cfg = cfg
        self.sinks = list(sinks)
        self.log = log or (lambda s: None)
        self.home = Home(cfg.home.lat, cfg.home.lon, cfg.home.alt_m)
        self.links = Links(on_frame=self._on_frame, signing=link_signing(cfg))
        self.swarm = Swarm(self.home, cfg.comm_range_m, cfg.p_tau, cfg.k)
        self.flight = Flight(cfg.home.alt_m, cfg.telemetry_hz, cfg.source_system, link_quality=self._link_quality)
        self.uploader = Uploader(cfg.source_system, link_quality=self._link_quality)
        self.supervisor = HeartbeatSupervisor(timeout_s=cfg.heartbeat_timeout_s, own_system=cfg.source_system)
        self.controller = Controller(self._params(), estimator)
        self.record = GcsRecord()
        self.tick_count = 0
        self.next_tick_t: float | None = None
        self.next_heartbeat = 0.0
        self.first_seen_wall: float | None = None
        self.started = False
        self.sink_errors = 0
        self.clock_rate = 1.0  # vehicle seconds per wall second, measured
        self._clock_ref: tuple[float, float] | None = None
        self._last_telemetry: dict[int, float] = {}
        self._worker = ThreadPoolExecutor(1, thread_name_prefix="antijam-control") if threaded else None
        self._pending: tuple[Future[Decision], float, float] | None = None
        self._tick_start = False
        self._guided_xy: dict[int, list[tuple[float, float]]] = {}
        self._guided_idle: dict[int, float] = {}
        self._alerted: set[str] = set()
        self.tick_errors = 0  # ticks that raised (counted, alerted, logged; the loop goes on)
        # the controller's slots and arrivals as of the last tick, for the I/O thread (the
        # worker changes the controller's own sets while a tick runs)
        self.slots: dict[int, tuple[float, float]] = {}
        self.reached: frozenset[int] = frozenset()
        self.peers: Any = None  # gcs.edge.peers.PeerVehicles when other parts of the swarm are heard over zenoh
        self.operator: Any = None  # gcs.app.orders.Operations when operator commands are taken (run_daemon)
        self._seen = (0, 0)  # vehicles in the last tick's snapshot: all, and from other parts
        # restarts (gcs.fleet.takeover): missions read back, restarted vehicles, fresh paths
        self.takeover = Takeover(self.home, self.swarm, self.flight, self.uploader, self.controller, self._say,
                                 cfg.source_system, self._link_quality, cfg.swarm_size)
        self.downloads = self.takeover.downloads

    @property
    def recovered(self) -> dict[int, Any]:
        """Missions read back and flown on, by sysid (``gcs.fleet.takeover.Adopted``)."""
        return self.takeover.recovered

    @property
    def restarts(self) -> dict[int, int]:
        """Vehicle restarts seen mid-mission, by sysid."""
        return self.takeover.restarts

    def _say(self, line: str) -> None:
        self.log(line)  # late-bound: a caller may replace ``log`` after construction

    def _params(self) -> ControlParams:
        c = self.cfg
        return ControlParams(
            target=(c.target.x, c.target.y), formation=c.formation, spacing_m=c.spacing_m,
            comm_range_m=c.comm_range_m, avoidance=c.avoidance, margin_m=c.margin_m,
            sigma_margin=c.sigma_margin, geofence=c.geofence, p_tau=c.p_tau, swarm_size=c.swarm_size,
        )

    # ---- lifecycle ----------------------------------------------------------------
    def open(self) -> None:
        for ep in self.cfg.endpoints:
            self.links.open(ep.label, ep.url, self.cfg.source_system, ep.baud)
        self._heartbeat(time.monotonic())

    def close(self, sinks: bool = True) -> None:
        """Stop the worker, close peers and links, and the sinks unless ``sinks`` is False."""
        if self._worker is not None:
            self._worker.shutdown(wait=True)
        if self.peers is not None:
            self.peers.close()
        if self.operator is not None:
            self.operator.close()
        self.links.close()
        if sinks:
            for s in self.sinks:
                self.close_sink(s)

    def close_sink(self, sink: Sink) -> None:
        """Close one sink (an error is counted, never raised)."""
        self._call(sink.close)

    def run(self, stop: threading.Event, done: Callable[[], bool] | None = None) -> None:
        """Step until ``stop`` is set or ``done()`` says so."""
        while not stop.is_set() and not (done is not None and done()):
            self.step()

    def step(self, max_wait_s: float = 0.05) -> None:
        """One pass: wait for frames (at most until the next timer), handle them, run timers and the tick."""
        now = time.monotonic()
        due = [t for t in (self.flight.next_timer(), self.uploader.next_timer(), self.downloads.next_timer(),
                           self.next_heartbeat, self.operator.next_timer() if self.operator is not None else None)
               if t is not None]
        wait = min([max_wait_s] + [t - now for t in due])
        for link, msg in self.links.poll(max(wait, 0.0)):
            self._ingest(link, msg, time.monotonic())
        now = time.monotonic()
        self._send_all(self.flight.handle_timer(now) + self.uploader.handle_timer(now) + self.downloads.handle_timer(now))
        if now >= self.next_heartbeat:
            self._heartbeat(now)
        self._supervise(now)
        self._guide(now)
        if self.operator is not None:  # queued operator commands, applied on this thread
            self._send_all(self.operator.poll(now))
        if self._pending is not None and self._pending[0].done():
            fut, t_tick, t0 = self._pending
            self._pending = None
            try:
                d = fut.result()
            except Exception as e:  # noqa: BLE001 - a tick that raises must not end the GCS
                self._tick_failed(t_tick, e)
            else:
                self._apply(t_tick, time.monotonic(), d, t0)
        t = self.swarm.t_s
        if self._pending is None and self.takeover.due(self.started):
            for sysid, wps, version in self.takeover.between_ticks(t, self.started):
                self._guided_xy.pop(sysid, None)
                if self.controller.held:  # planned once the operator resumes
                    self.controller.mark_unsent(sysid, "fresh")
                else:
                    self._start_upload(sysid, wps, version, "fresh", now, t)
            self._snapshot_controller()
        if self.swarm.vehicles and self._pending is None and (self.next_tick_t is None or t >= self.next_tick_t):
            period = 1.0 / self.cfg.loop_hz
            # on the period's grid; a loop that fell behind skips the missed ticks, no burst
            nxt = t + period if self.next_tick_t is None else self.next_tick_t + period
            self.next_tick_t = nxt if nxt > t else t + period
            self._measure_clock(t, now)
            if self._worker is None:
                try:
                    self.tick(t, now)
                except Exception as e:  # noqa: BLE001 - as on the worker
                    self._tick_failed(t, e)
            else:  # the tracker and planner run beside the I/O: round trips never wait for them
                self._pending = (self._worker.submit(self._prepare(t, now)), t, time.perf_counter())

    def _tick_failed(self, t: float, e: Exception) -> None:
        """A tick raised: counted (``tick_errors``), alerted once per message, logged; the loop goes on."""
        self.tick_errors += 1
        self.tick_count += 1
        msg = f"control tick failed: {type(e).__name__}: {e}"
        if msg not in self._alerted:
            self.log(f"t={t:.1f}s: {msg}")
        self._record(t, Decision(t=t, alerts=[msg]))
        self._publish(t, Decision(t=t), 0.0)

    def _snapshot_controller(self) -> None:
        """Copy the controller's slots and arrivals for the I/O thread (call while no tick runs)."""
        self.slots = dict(self.controller.goals)
        self.reached = frozenset(self.controller.arrived)

    def _guide(self, now: float) -> None:
        """Repositioned vehicles whose uploads still run: on to the next waypoint once at one;
        and a vehicle idle in GUIDED or LOITER with our mission on board, not arrived, is told
        to fly it (AUTO). Nothing while the operator holds the swarm."""
        if self.controller.held:
            self._guided_idle.clear()
            return
        for sysid, v in self.swarm.vehicles.items():
            if v.fix is None or v.lost:
                continue
            k = self.uploader.guided_index(sysid)
            wps = self._guided_xy.get(sysid)
            if k is not None and wps and k < len(wps) and math.dist((v.fix.x, v.fix.y), wps[k]) <= GUIDED_NEXT_M:
                self._send_all(self.uploader.step_guided(sysid, now))
            idle = (self.started and v.custom_mode in IDLE_MODES and not self.uploader.busy(sysid)
                    and self.uploader.active_version(sysid) > 0 and sysid not in self.reached
                    and (self.operator is None or sysid not in self.operator.modes))
            since = self._guided_idle.setdefault(sysid, now) if idle else self._guided_idle.pop(sysid, None)
            if idle and self.takeover.may_resume(sysid, now) and since is not None and now - since >= GUIDED_IDLE_S:
                self._guided_idle.pop(sysid, None)
                self._send_all(self.uploader.resume_auto(sysid, now))

    def _measure_clock(self, t: float, now: float) -> None:
        """How fast the vehicles' clock runs against the wall clock (x1 real, x10 a fast stub)."""
        if self._clock_ref is None or t < self._clock_ref[0]:
            self._clock_ref = (t, now)
            return
        dt_v, dt_w = t - self._clock_ref[0], now - self._clock_ref[1]
        if dt_w >= 2.0:
            self.clock_rate = 0.5 * self.clock_rate + 0.5 * max(dt_v / dt_w, 0.1)
            self._clock_ref = (t, now)

    # ---- ingest -------------------------------------------------------------------
    def _ingest(self, link: Link, msg: Any, now: float) -> None:
        new = msg.get_srcSystem() not in self.swarm.vehicles
        v = self.swarm.handle(msg, link.label, now)
        if v is None:
            return
        if new:
            self.first_seen_wall = self.first_seen_wall or now
            self.log(f"found vehicle {v.sysid} on {link.label}")
            self._send_all(self.flight.add(v.sysid, now, v.comp_id))
        if link.label != v.primary:
            return
        kind = msg.get_type()
        if kind == "HEARTBEAT":
            self.supervisor.handle_message(msg, now)
            self._on_supervisor(self.supervisor.poll_events())
        self._send_all(self.flight.handle_message(v.sysid, msg, now) + self.uploader.handle_message(v.sysid, msg, now))
        if self.operator is not None:  # ACKs of the operator's mode commands
            self._send_all(self.operator.handle_message(v.sysid, msg, now))
        for s in self.flight.take_rtt_samples(v.sysid):
            v.note_rtt(s)
        self._send_all(self.takeover.on_message(v, msg, now, self.started))
        if kind == "GLOBAL_POSITION_INT":
            self.flight.update(v.sysid, v.airborne_alt_m, v.armed)
            self._telemetry(v)

    def _supervise(self, now: float) -> None:
        self.supervisor.handle_timer(now)
        self._on_supervisor(self.supervisor.poll_events())
        for v in self.swarm.vehicles.values():
            v.failover(now, self.cfg.heartbeat_timeout_s / 2)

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

    # ---- the control tick ---------------------------------------------------------
    def tick(self, t: float, now: float) -> Decision:
        """One control tick here and now (the loop runs them on its worker thread)."""
        t0 = time.perf_counter()
        return self._apply(t, now, self._prepare(t, now)(), t0)

    def _prepare(self, t: float, now: float) -> Callable[[], Decision]:
        """The controller's input, taken on the I/O thread; the call runs anywhere, since
        only the controller's own state is touched while it runs."""
        views = self._views()
        start = self._ready_to_start(now)
        if start and self.downloads.results and self.takeover.adopt(t, now):
            start = False  # the missions read back are flown on: no first plan over them
            self.started = True
            self.record.first_upload_t = t
            self.record.goals = dict(self.controller.goals)
            self._snapshot_controller()
        snap = self.swarm.snapshot() if self.started or start else None
        rows = self.peers.snapshot_rows(self.clock_rate) if self.peers is not None else None
        if snap is not None and rows is not None:
            from gcs.edge.peers import merge_snapshot

            snap = merge_snapshot(snap, rows)
        self._seen = (snap.n if snap is not None else 0, rows.n if rows is not None else 0)
        remote = rows.points() if rows is not None else []
        reaction_m = self.cfg.speed_mps * (self.clock_rate * REACTION_WALL_S + 1.0 / self.cfg.loop_hz + REACTION_TURN_S)
        busy, rate = bool(self.uploader.running), self.clock_rate
        self._tick_start = start
        return lambda: self.controller.tick(t, snap, views, start, busy=busy, reaction_m=reaction_m, clock_rate=rate,
                                            remote=remote)

    def _apply(self, t: float, now: float, d: Decision, t0: float) -> Decision:
        """Act on a decision on the I/O thread: start its uploads, record, publish."""
        start = self._tick_start
        if start and not self.started and d.uploads:
            self.started = True
            self.record.first_upload_t = t
            self.record.goals = dict(self.controller.goals)
            self.log(f"t={t:.1f}s: first plan for {len(d.uploads)} vehicles")
        for req in d.uploads:
            if self.controller.held or not self.flight.ready(req.sysid):
                # held since the tick began, or restarted/landed meanwhile: planned again later
                self.controller.mark_unsent(req.sysid, req.reason)
                continue
            self._start_upload(req.sysid, req.waypoints, req.version, req.reason, now, t, req.urgent)
        self._snapshot_controller()
        self._record(t, d)
        self.tick_count += 1
        self._publish(t, d, (time.perf_counter() - t0) * 1e3)
        return d

    def _views(self) -> list[VehicleView]:
        out = []
        for sysid, v in sorted(self.swarm.vehicles.items()):
            if v.fix is None or v.conflict is not None:
                continue
            out.append(VehicleView(sysid, v.fix.x, v.fix.y, self.flight.ready(sysid), v.mission_seq, v.lost,
                                   self.uploader.active_version(sysid), v.p, self.uploader.busy(sysid),
                                   self.uploader.guided_index(sysid)))
        return out

    def _ready_to_start(self, now: float) -> bool:
        if self.started or self.downloads.pending:
            return False
        vs = [v for v in self.swarm.vehicles.values() if v.conflict is None]
        ready = [v for v in vs if self.flight.ready(v.sysid)]
        if not ready:
            return False
        settled = [v for v in vs if self.flight.ready(v.sysid) or v.lost or self.flight.phase(v.sysid) == "failed"]
        waited = self.first_seen_wall is not None and now - self.first_seen_wall >= self.cfg.discovery_s
        if self.downloads.results and waited and len(settled) == len(vs):
            return True  # missions read back fly on: no waiting for a vehicle that may never answer
        if self.cfg.vehicles is not None:
            return len(settled) >= self.cfg.vehicles
        return waited and len(settled) == len(vs)

    def mission_items(self, waypoints: list[tuple[float, float]], in_flight: bool) -> list[MissionItem]:
        """Item 0 = home, then the waypoints at the flight altitude; the last one is the slot."""
        alt = self.cfg.home.alt_m
        items = [waypoint(0, self.home.lat, self.home.lon, 0.0)]
        for i, (x, y) in enumerate(waypoints, start=1):
            lat, lon = self.home.to_global(x, y)
            last = i == len(waypoints)
            items.append(waypoint(i, lat, lon, alt, accept_radius_m=SLOT_ACCEPT_M if last else 0.0))
        if in_flight and len(items) > 1:
            from dataclasses import replace
            items[1] = replace(items[1], current=1)  # the vehicle goes on with item 1 at once
        return items

    def _start_upload(self, sysid: int, wps: list[tuple[float, float]], version: int, reason: str, now: float, t: float,
                      urgent: bool = False) -> None:
        v = self.swarm.vehicles.get(sysid)
        if v is None:
            return
        in_flight = self.uploader.active_version(sysid) > 0
        guided = None
        if urgent and wps:
            guided = [(int(round(la * 1e7)), int(round(lo * 1e7)), self.cfg.home.alt_m)
                      for la, lo in (self.home.to_global(x, y) for x, y in wps)]
            self._guided_xy[sysid] = list(wps)
        self._send_all(self.uploader.upload(sysid, self.mission_items(wps, in_flight), version, in_flight, now, v.comp_id,
                                            guided=guided))
        self._emit("on_plan", PlanReport(sysid, t, list(wps), reason, False))

    def _record(self, t: float, d: Decision) -> None:
        rec = self.record
        rec.end_t = t
        rec.replans = self.controller.replans
        for sysid in self.controller.arrived:
            rec.arrival_t.setdefault(sysid, t)
        est = d.estimate
        if est is not None and est.informative and est.jammers and self.started:
            live = self.swarm.live()
            if live:
                cx = sum(v.fix.x for v in live) / len(live)  # type: ignore[union-attr]
                cy = sum(v.fix.y for v in live) / len(live)  # type: ignore[union-attr]
                j = est.jammers[0]
                rec.estimates.append({"t": t, "x": j.x, "y": j.y, "centroid": (cx, cy)})
        c = self.uploader.counters
        rec.uploads = {"missions": c["done"], "retries": c["retries"], "failures": c["failed"], "repositions": c["repositions"]}
        ops = self.operator.alerts() if self.operator is not None and hasattr(self.operator, "alerts") else []
        for a in d.alerts + self.swarm.alerts() + self.flight.alerts + ops:
            if a not in self._alerted:
                self._alerted.add(a)
                rec.alerts.append(a)
                self.log(f"alert: {a}")

    # ---- done? --------------------------------------------------------------------
    def finished(self) -> bool:
        """Every vehicle has arrived at its slot or is lost (after the first plan)."""
        if not self.started:
            return False
        return all(s in self.reached or v.lost for s, v in self.swarm.vehicles.items() if v.conflict is None)

    # ---- output -------------------------------------------------------------------
    def _send_all(self, out: list[tuple[int, Any]]) -> None:
        for sysid, msg in out:
            v = self.swarm.vehicles.get(sysid)
            if v is not None and v.primary is not None:
                self.links.send(v.primary, msg)

    def _heartbeat(self, now: float) -> None:
        self.next_heartbeat = now + HEARTBEAT_PERIOD_S
        self.links.broadcast(M.MAVLink_heartbeat_message(M.MAV_TYPE_GCS, M.MAV_AUTOPILOT_INVALID, 0, 0, M.MAV_STATE_ACTIVE, 3))

    def _link_quality(self, sysid: int) -> tuple[float, float]:
        v = self.swarm.vehicles.get(sysid)
        if v is None:
            return 0.1, 0.0
        return (v.rtt_s if v.rtt_s is not None else 0.1), max(v.link_loss, v.p)

    def _telemetry(self, v: Vehicle) -> None:
        f = v.fix
        if f is None or f.t_s - self._last_telemetry.get(v.sysid, -math.inf) < TELEMETRY_PERIOD_S:
            return
        self._last_telemetry[v.sysid] = f.t_s
        self._emit("on_telemetry", VehicleReport(
            sysid=v.sysid, t=f.t_s, x=f.x, y=f.y, alt_m=f.alt_m, lat=f.lat, lon=f.lon, vx=f.vx, vy=f.vy,
            p=v.p, dpdt=v.dpdt, p_source=v.p_source, link=v.link_state, mode=v.mode, armed=v.armed,
            mission_seq=v.mission_seq, mission_count=v.mission_total, link_loss=v.link_loss, rtt_s=v.rtt_s))

    def _publish(self, t: float, d: Decision, tick_ms: float) -> None:
        if d.estimate is not None:
            self._emit("on_estimate", t, d.estimate)
        lost = sorted(s for s, v in self.swarm.vehicles.items() if v.lost)
        stats = [l.stats for l in self.links.links.values()]
        counters = {"bad_frames": sum(s.bad_frames for s in stats), "frames_in": sum(s.frames_in for s in stats),
                    "frames_out": sum(s.frames_out for s in stats), "replans": self.controller.replans,
                    "sink_errors": self.sink_errors, "tick_errors": self.tick_errors, "vehicles_seen": self._seen[0], "peer_vehicles": self._seen[1]}
        if self.peers is not None:
            counters["peer_bad_payloads"] = self.peers.bad_payloads
        self._emit("on_status", StatusReport(t=t, tick=self.tick_count, vehicles=len(self.swarm.vehicles), lost=lost,
                                            reached=sorted(self.controller.arrived), uploads=self.uploader.counters,
                                            tick_ms=tick_ms, alerts=list(self.record.alerts[-5:]), counters=counters))

    def _on_frame(self, raw: bytes, wall: float, outgoing: bool) -> None:
        for s in self.sinks:
            self._call(s.on_mavlink, raw, wall, outgoing)

    def _emit(self, method: str, *args: Any) -> None:
        for s in self.sinks:
            self._call(getattr(s, method), *args)

    def _call(self, fn: Callable[..., Any], *args: Any) -> None:
        try:
            fn(*args)
        except Exception as e:  # a sink must never stop the GCS
            self.sink_errors += 1
            if self.sink_errors <= 3:
                print(f"antijam gcs: sink error: {type(e).__name__}: {e}", file=sys.stderr)


def _daemon_sinks(cfg: GcsConfig) -> list[Any]:
    """Zenoh fan-out and the .tlog, as configured, when their modules are there."""
    sinks: list[Any] = []
    if cfg.zenoh.enabled:
        from gcs.edge.fanout import ZenohSink

        # ZenohSink takes one listen and one connect endpoint; two peers behind one router
        # hear nothing of each other, so the configured mode (client) matters.
        sinks.append(ZenohSink(swarm=cfg.swarm, listen=cfg.zenoh.listen[0] if cfg.zenoh.listen else None,
                               connect=cfg.zenoh.connect[0] if cfg.zenoh.connect else None,
                               mode=cfg.zenoh.mode, multicast_scouting=cfg.zenoh.multicast_scouting))
    if cfg.tlog:
        from gcs.edge.tlog import TlogSink

        sinks.append(TlogSink(cfg.tlog))
    return sinks


def run_daemon(cfg: GcsConfig, quiet: bool = False) -> int:
    """``antijam gcs``: run until SIGINT/SIGTERM, then close links and sinks cleanly."""
    import signal

    stop = threading.Event()

    def _stop(signum: int, frame: Any) -> None:
        stop.set()

    signal.signal(signal.SIGINT, _stop)
    signal.signal(signal.SIGTERM, _stop)
    say = (lambda s: None) if quiet else (lambda s: print(f"antijam gcs: {s}", flush=True))
    sinks = _daemon_sinks(cfg)
    svc = Service(cfg, sinks, make_estimator(cfg), log=say)
    if cfg.swarm_size is not None and sinks and hasattr(sinks[0], "session"):
        from gcs.edge.peers import PeerVehicles

        svc.peers = PeerVehicles(sinks[0].session, cfg.swarm, lambda: set(svc.swarm.vehicles))
        say(f"one part of a swarm of {cfg.swarm_size}: other parts' vehicles heard on zenoh")
    if sinks and hasattr(sinks[0], "session"):
        from gcs.app.orders import attach_operator

        svc.operator = attach_operator(svc, sinks[0].session)  # None when operator commands are off
    svc.open()
    say(f"listening on {len(cfg.endpoints)} endpoint(s): {', '.join(e.label for e in cfg.endpoints)}")
    try:
        svc.run(stop)
    finally:
        svc.close()
        say(f"stopped after {svc.tick_count} ticks; uploads {svc.uploader.counters}")
    return 0
