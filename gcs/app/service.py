"""The ground-control service: an adapter between the links, the station and the sinks.

It decides nothing. One loop (``Service.step``) waits on every link at once
(``gcs.edge.link.Links``) until the one timer is due (the earliest of the station's
machines, the GCS heartbeat and the loop's cap), hands each frame to the station
(``gcs.fleet.station.Station``: the sans-IO decisions, which return the messages to send),
sends what comes back on the link the vehicle is heard on, runs the station's timers, and
turns the station's events into sink reports and the run's record. It reads the wall
clock in one place (``clock``) and passes ``now`` down.

The control tick (tracker + planner, tens of ms on a loaded machine, more when the
tracker reseeds) runs on one worker thread: its input is taken on the I/O thread, its
decision acted on there when it is done, and nothing the tick reads is changed while it
runs, so a mission transfer's round trips never wait for it (at ``--speed 10`` a 100 ms
stall is 5 m of flight per round trip). Operator orders and a restart's fresh paths are
handed to the controller between ticks, on the I/O thread, so the controller needs no
lock. Clocks (DESIGN "Time"): protocol timeouts and heartbeat supervision use the wall
clock; the control loop runs at ``loop_hz`` in *vehicle* time (the swarm's newest
``time_boot_ms``), so against a stub at ``--speed 10`` it ticks ten times as often in wall
time, and reports carry vehicle seconds. Sinks are called on this thread and must not
block; one that raises is counted and skipped, never allowed to stop the loop.

Restarts (``gcs.fleet.takeover``, through the station): a vehicle found flying a mission
before the first plan has it read back and flown on; one that restarted is taken off
again and given a fresh path to its slot. How the daemon's parts are built and joined:
``gcs.app.assembly``.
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
from gcs.app.report import GcsRecord
from gcs.app.assembly import make_station
from gcs.control.controller import Decision
from gcs.edge.link import Link, Links
from gcs.edge.sink import PlanReport, Sink, StatusReport, VehicleReport
from gcs.app.logline import event_line
from gcs.fleet.events import MissionUploaded, PlanSent, Repositioned, SwarmStarted
from gcs.fleet.station import Station
from gcs.protocol.mission_types import DIALECT as M

# Telemetry goes to the sinks at most this often per vehicle (vehicle seconds).
TELEMETRY_PERIOD_S = 0.2
# The GCS heartbeat (MAVLink: 1 Hz); it is also what makes a udpout peer talk to us.
HEARTBEAT_PERIOD_S = 1.0
# Reaction distance added to every zone: a threatened vehicle gets a reposition command
# (fast retries) about one control tick plus this much wall time after the zone changed,
# a control period later at worst, and then needs about REACTION_TURN_S (vehicle s) to turn away.
REACTION_WALL_S = 0.1
REACTION_TURN_S = 0.5
MAX_UPLOAD_WALL_S = 0.5
# A change of the speed planned with this large is a log line (m/s).
PLAN_SPEED_SAID_MPS = 0.5
# How late the link-loss P is (vehicle s): half its window (gcs.fleet.loss.RECENT_S).
LOSS_LAG_S = 1.0


class Service:
    """The GCS. ``open()``, then ``step()`` in a loop (or ``run()``), then ``close()``.

    ``station``: the decisions (built from ``cfg`` when not given); ``peers``: other parts
    of the swarm heard over zenoh (``gcs.edge.peers.PeerVehicles``); ``operator``: operator
    commands (``gcs.app.orders.Operations``)."""

    def __init__(self, cfg: GcsConfig, sinks: Sequence[Sink] = (), estimator: Any = None,
                 log: Callable[[str], None] | None = None, threaded: bool = True, *,
                 station: Station | None = None, peers: Any = None, operator: Any = None,
                 clock: Callable[[], float] = time.monotonic) -> None:
        self.cfg = cfg
        self.sinks = list(sinks)
        self.log = log or (lambda s: None)
        self.station = station or make_station(cfg, estimator, lambda line: self.log(line))
        self.peers, self.operator, self.clock = peers, operator, clock
        self.links = Links(on_frame=self._on_frame, signing=link_signing(cfg))
        self.record = GcsRecord()
        self.tick_count = 0
        self.next_tick_t: float | None = None
        self.next_heartbeat = 0.0
        self.sink_errors = 0
        self.tick_errors = 0  # ticks that raised (counted, alerted, logged; the loop goes on)
        self.clock_rate = 1.0  # vehicle seconds per wall second, measured
        self._clock_ref: tuple[float, float] | None = None
        self._last_telemetry: dict[int, float] = {}
        self._worker = ThreadPoolExecutor(1, thread_name_prefix="antijam-control") if threaded else None
        self._pending: tuple[Future[Decision], float, float] | None = None
        self._seen = (0, 0)  # vehicles in the last tick's snapshot: all, and from other parts
        self._lost_said: set[int] = set()  # vehicles whose loss was logged (a recovery is logged too)
        self._plan_said = 0.0  # the speed planned with, as last logged (m/s)

    # the station's parts, for callers that watch a flight (run, tests)
    swarm = property(lambda self: self.station.swarm)
    uploader = property(lambda self: self.station.uploader)
    controller = property(lambda self: self.station.controller)
    started = property(lambda self: self.station.started)
    restarts = property(lambda self: self.station.takeover.restarts, doc="Vehicle restarts seen mid-mission.")
    recovered = property(lambda self: self.station.takeover.recovered, doc="Missions read back and flown on.")

    def finished(self) -> bool:
        """Every vehicle has arrived at its slot or is lost (after the first plan)."""
        return self.station.finished()

    # ---- lifecycle ----------------------------------------------------------------
    def open(self) -> None:
        for ep in self.cfg.endpoints:
            self.links.open(ep.label, ep.url, self.cfg.source_system, ep.baud)
        self._heartbeat(self.clock())

    def close(self, sinks: bool = True) -> None:
        """Stop the worker, close peers and links, and the sinks unless ``sinks`` is False."""
        if self._worker is not None:
            self._worker.shutdown(wait=True)
        for part in (self.peers, self.operator):
            if part is not None:
                part.close()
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
        """One pass: wait for frames (at most until the one timer), hand them on, run timers and the tick."""
        st = self.station
        now = self.clock()
        due = min(t for t in (st.next_timer(), self.next_heartbeat, self._tick_due(now), now + max_wait_s)
                  if t is not None)
        for link, msg in self.links.poll(max(due - now, 0.0)):
            self._ingest(link, msg, self.clock())
        now = self.clock()
        self._send_all(st.handle_timer(now))
        if now >= self.next_heartbeat:
            self._heartbeat(now)
        if self._pending is not None and self._pending[0].done():
            fut, t_tick, t0 = self._pending
            self._pending = None
            try:
                d = fut.result()
            except Exception as e:  # noqa: BLE001 - a tick that raises must not end the GCS
                self._tick_failed(t_tick, e)
            else:
                self._apply(t_tick, self.clock(), d, t0)
        t = st.swarm.t_s
        if self._pending is None:  # between ticks: operator orders, then a restart's fresh paths
            if self.operator is not None:
                self._send_all(self.operator.poll(now))
            self._send_all(st.between_ticks(t, now))
        self._take_events()
        if st.swarm.vehicles and self._pending is None and (self.next_tick_t is None or t >= self.next_tick_t):
            self._schedule_tick(t, now)

    def _tick_due(self, now: float) -> float | None:
        """Wall time the next tick is due, from the vehicles' clock rate (None: not scheduled)."""
        if self._pending is not None or self.next_tick_t is None:
            return None
        return now + max(self.next_tick_t - self.station.swarm.t_s, 0.0) / max(self.clock_rate, 1e-3)

    def _schedule_tick(self, t: float, now: float) -> None:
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
        if not self.record.said(msg):
            self.log(f"t={t:.1f}s: {msg}")
        self._record(t, Decision(t=t, alerts=[msg]))
        self._publish(t, Decision(t=t), 0.0)

    def _measure_clock(self, t: float, now: float) -> None:
        """How fast the vehicles' clock runs against the wall clock (x1 real, x10 a fast stub)."""
        if self._clock_ref is None or t < self._clock_ref[0]:
            self._clock_ref = (t, now)
            return
        dt_v, dt_w = t - self._clock_ref[0], now - self._clock_ref[1]
        if dt_w >= 2.0:
            self.clock_rate = 0.5 * self.clock_rate + 0.5 * max(dt_v / dt_w, 0.1)
            self._clock_ref = (t, now)

    def _ingest(self, link: Link, msg: Any, now: float) -> None:
        self._send_all(self.station.handle_frame(link.label, msg, now))
        v = self.station.swarm.vehicles.get(msg.get_srcSystem())
        if v is not None and v.primary == link.label and msg.get_type() == "GLOBAL_POSITION_INT":
            self._telemetry(v)

    # ---- the control tick ---------------------------------------------------------
    def tick(self, t: float, now: float) -> Decision:
        """One control tick here and now (the loop runs them on its worker thread)."""
        t0 = time.perf_counter()
        return self._apply(t, now, self._prepare(t, now)(), t0)

    def _prepare(self, t: float, now: float) -> Callable[[], Decision]:
        """The controller's input, taken on the I/O thread; the call runs anywhere, since
        nothing it reads is changed while it runs."""
        st = self.station
        views, start, snapshot = st.tick_input(t, now)
        self._take_events()
        snap = st.swarm.snapshot() if snapshot else None
        rows = self.peers.snapshot_rows(self.clock_rate) if self.peers is not None else None
        if snap is not None and rows is not None:
            from gcs.edge.peers import merge_snapshot

            snap = merge_snapshot(snap, rows)
        self._seen = (snap.n if snap is not None else 0, rows.n if rows is not None else 0)
        remote = rows.points() if rows is not None else []
        # the distance flown in one control-and-upload cycle at the speed planned with: the larger of
        # the cruise told and the fastest measured (gcs.fleet.speed); the upload's time as measured
        act_s = self.clock_rate * self.upload_wall_s() + REACTION_TURN_S
        cycle_s = 1.0 / self.cfg.loop_hz + act_s
        plan_mps = st.speeds.plan_speed([v.sysid for v in views])
        # the controller adds how far the fastest vehicle flew since the last tick (the control
        # period, longer when a tick came late): the period is not counted here a second time
        reaction_m = plan_mps * act_s
        if abs(plan_mps - self._plan_said) >= PLAN_SPEED_SAID_MPS:
            self._plan_said = plan_mps
            self.log(f"t={t:.1f}s: planning with {plan_mps:.1f} m/s (told {st.speeds.target_mps:.1f} m/s, fastest measured "
                     f"{max([c for v in views if (c := st.speeds.cruise(v.sysid)) is not None], default=0.0):.1f} m/s): "
                     f"reaction distance {plan_mps * cycle_s:.1f} m over a {cycle_s:.2f} s cycle")
        busy, rate, ctl, cruise = bool(st.uploader.running), self.clock_rate, st.controller, st.speeds.planned_mps
        return lambda: ctl.tick(t, snap, views, start, busy=busy, reaction_m=reaction_m, clock_rate=rate, remote=remote,
                                speed_mps=cruise, cycle_s=cycle_s + LOSS_LAG_S)

    def upload_wall_s(self) -> float:
        """Wall s for a command to turn a vehicle (an urgent mission's DO_REPOSITION, one round
        trip): the median smoothed round trip of the vehicles (``Vehicle.rtt``, fed by every
        request they answered), between ``REACTION_WALL_S`` and ``MAX_UPLOAD_WALL_S``. (The
        tick-to-ACK times in the report include queueing behind other uploads on a loaded
        machine; at ``--speed 20`` they made zones 50 m wider and a vehicle inside one.)"""
        rtts = sorted(r for v in self.station.swarm.live() if (r := v.rtt_s) is not None)
        mid = rtts[len(rtts) // 2] if rtts else REACTION_WALL_S
        return min(max(REACTION_WALL_S, mid), MAX_UPLOAD_WALL_S)

    def _apply(self, t: float, now: float, d: Decision, t0: float) -> Decision:
        """Hand a decision to the station on the I/O thread, send what it starts, record, publish."""
        decided_at = now - (time.perf_counter() - t0)  # the wall time the tick began
        self._send_all(self.station.apply(t, now, d, decided_at))
        for note in d.notes:
            self.log(f"t={t:.1f}s: {note}")
        self._take_events()
        self._record(t, d)
        self.tick_count += 1
        self._publish(t, d, (time.perf_counter() - t0) * 1e3)
        return d

    def _take_events(self) -> None:
        for ev in self.station.poll_events():
            line = event_line(ev)
            if line is not None:
                self.log(f"t={self.station.swarm.t_s:.1f}s: {line}")
            if isinstance(ev, PlanSent):
                self._emit("on_plan", PlanReport(ev.sysid, ev.t, list(ev.waypoints), ev.reason, False))
            elif isinstance(ev, SwarmStarted):
                self.record.first_upload_t, self.record.goals = ev.t, dict(ev.goals)
            elif isinstance(ev, MissionUploaded) and ev.reaction_s is not None:
                self.record.reaction_mission_s.append(ev.reaction_s)
            elif isinstance(ev, Repositioned) and ev.reaction_s is not None:
                self.record.reaction_reposition_s.append(ev.reaction_s)

    def _record(self, t: float, d: Decision) -> None:
        rec, st = self.record, self.station
        rec.end_t = t
        rec.replans = st.controller.replans
        for sysid in st.controller.arrived:
            rec.arrival_t.setdefault(sysid, t)
        est = d.estimate
        if est is not None and est.informative and est.jammers and st.started:
            live = st.swarm.live()
            if live:
                cx = sum(v.fix.x for v in live) / len(live)  # type: ignore[union-attr]
                cy = sum(v.fix.y for v in live) / len(live)  # type: ignore[union-attr]
                j = est.jammers[0]
                rec.add_estimate({"t": t, "x": j.x, "y": j.y, "r_tau_m": j.r_tau_m, "zone_std_m": j.zone_std_m,
                                  "centroid": (cx, cy)})
        c = st.uploader.counters
        rec.uploads = {"missions": c["done"], "retries": c["retries"], "failures": c["failed"], "repositions": c["repositions"]}
        for a in d.alerts + st.alerts():
            if rec.add_alert(a):
                self.log(f"alert: {a}")

    # ---- output -------------------------------------------------------------------
    def _send_all(self, out: list[tuple[int, Any]]) -> None:
        for sysid, msg in out:
            v = self.station.swarm.vehicles.get(sysid)
            if v is not None and v.primary is not None:
                self.links.send(v.primary, msg)

    def _heartbeat(self, now: float) -> None:
        self.next_heartbeat = now + HEARTBEAT_PERIOD_S
        self.links.broadcast(M.MAVLink_heartbeat_message(M.MAV_TYPE_GCS, M.MAV_AUTOPILOT_INVALID, 0, 0, M.MAV_STATE_ACTIVE, 3))

    def _telemetry(self, v: Any) -> None:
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
        st = self.station
        lost = sorted(s for s, v in st.swarm.vehicles.items() if v.lost)
        self._say_losses(t, set(lost))
        stats = [l.stats for l in self.links.links.values()]
        counters = {"bad_frames": sum(s.bad_frames for s in stats), "frames_in": sum(s.frames_in for s in stats),
                    "frames_out": sum(s.frames_out for s in stats), "replans": st.controller.replans,
                    "sink_errors": self.sink_errors, "tick_errors": self.tick_errors, "vehicles_seen": self._seen[0], "peer_vehicles": self._seen[1]}
        if self.peers is not None:
            counters["peer_bad_payloads"] = self.peers.bad_payloads
        self._emit("on_status", StatusReport(t=t, tick=self.tick_count, vehicles=len(st.swarm.vehicles), lost=lost,
                                            reached=sorted(st.controller.arrived), uploads=st.uploader.counters,
                                            tick_ms=tick_ms, alerts=list(self.record.recent_alerts)[-5:], counters=counters,
                                            held=st.modes.held, target=st.controller.target))

    def _say_losses(self, t: float, lost: set[int]) -> None:
        for sysid in sorted(lost - self._lost_said):
            self.log(f"t={t:.1f}s: vehicle {sysid} lost (silent for {self.cfg.heartbeat_timeout_s:g} s)")
        for sysid in sorted(self._lost_said - lost):
            self.log(f"t={t:.1f}s: vehicle {sysid} heard again")
        self._lost_said = lost

    def status_line(self) -> str:
        """One line on the swarm now (the daemon's every 10 s, the demo's progress)."""
        vs = self.swarm.vehicles
        lost = sum(1 for v in vs.values() if v.lost)
        c = self.uploader.counters
        est = self.controller.last_estimate
        e = ""
        if est is not None and est.informative and est.jammers:
            j = est.jammers[0]
            e = f", jammer est ({j.x:.0f}, {j.y:.0f}) r={j.r_tau_m:.0f} m"
        held = " HOLD" if self.station.modes.held else ""
        return (f"t={self.swarm.t_s:5.1f}s vehicles={len(vs)} arrived={len(self.controller.arrived)} lost={lost} "
                f"missions={c['done']} retries={c['retries']} replans={self.controller.replans}{held}{e}")

    def summary(self) -> dict[str, Any]:
        """What the run did, for the exit line (JSON-able)."""
        st = self.station
        return {"t_s": round(st.swarm.t_s, 2), "ticks": self.tick_count, "vehicles": sorted(st.swarm.vehicles),
                "reached": sorted(st.controller.arrived), "lost": sorted(s for s, v in st.swarm.vehicles.items() if v.lost),
                "uploads": dict(st.uploader.counters), "alerts": self.record.alerts_total,
                "tick_errors": self.tick_errors, "sink_errors": self.sink_errors}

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
