"""The stub's event loop: one thread, one selector over every vehicle's UDP socket.

Vehicle ``i`` (sysid ``i + 1``) listens on ``host:(base_port + i)`` and replies to the
address it last heard a valid MAVLink frame from (validly signed, where signing is
required). Each turn of the loop advances the
world to the simulated clock, delivers what arrived (through the jammed link), runs
the mission protocol timers (wall clock) and sends the telemetry that is due
(simulated clock). ``run()`` serves in a background thread for tests and embedding;
``Stub.serve()`` is what ``python -m sitl_stub`` runs in the main thread.
"""
from __future__ import annotations

import errno
import math
import selectors
import socket
import threading
import time
from collections import Counter
from collections.abc import Callable, Iterator
from contextlib import contextmanager
from pathlib import Path
from typing import Any

import numpy as np

from gcs.protocol.signing import SigningConfig
from models.world.field import make_field
from models.world.formation import slots
from models.world.geo import Home
from models.world.scenario import Scenario
from sitl_stub.autopilot import MODE_NAMES
from sitl_stub.clock import SimClock
from sitl_stub.link import JammedLink, RadioSettings
from sitl_stub.telemetry import BUILDERS, JAM_KEYS, StreamTable
from sitl_stub.truth import MIN_WALL_S, TruthRecorder, write_atomic
from sitl_stub.vehicle import COUNTER_NAMES, Vehicle
from sitl_stub.world import World, StepEvents

STEP_MAX_S = 0.05  # longest world step (simulated s)
STEP_MIN_S = 0.01  # the world is not stepped more finely than this (simulated s)
WAIT_MIN_S, WAIT_MAX_S = 0.001, 0.05  # bounds of one select() wait (wall s)
PROGRESS_PERIOD_S = 10.0  # simulated seconds between progress lines
RECV_BURST = 64  # datagrams read from one socket per turn, so no vehicle starves the rest
# CPU seconds of the stub's thread one turn may spend reading, so a flood leaves the sending its
# share; the sockets are served from a rotating start, so the budget does not always end on the
# same ones. CPU, not wall: on a busy machine (or beside the threads of a test process) the wall
# clock runs on while the thread waits for a core or the GIL, and a wall budget spent waiting read
# nothing: one datagram a turn or none, and the backlog grew to seconds (a mission upload's items
# answered 7 s late, the GCS's resends piling up behind them). Each readable socket is read at
# least once a turn, so input always moves.
RECV_BUDGET_S = 0.004


class PortInUseError(OSError):
    """A vehicle's UDP port is taken; the message is one line naming the port and the vehicle."""


def start_positions(scenario: Scenario) -> np.ndarray:
    """Each vehicle's launch point (N, 2): its formation slot around the start, facing the target."""
    sw, tgt = scenario.swarm, scenario.target
    heading = math.atan2(tgt.y - sw.start.y, tgt.x - sw.start.x)
    return np.array([sw.start.x, sw.start.y]) + slots(sw.vehicles, sw.formation, sw.spacing_m, heading)


class Stub:
    """N simulated vehicles behind jammed links, served over UDP."""

    def __init__(self, scenario: Scenario, base_port: int = 14540, speed: float = 1.0, host: str = "127.0.0.1",
                 truth_out: str | Path | None = None, progress: Callable[[str], None] | None = None,
                 signing: SigningConfig | None = None, autopilot: str | None = None) -> None:
        self.scenario = scenario
        self.speed = float(speed)
        self.truth_out = Path(truth_out) if truth_out is not None else None
        self.progress = progress
        law = make_field(scenario)
        self.world = World(start_positions(scenario), law, scenario.world.p_tau, scenario.swarm.speed_mps)
        silent = (() if scenario.radio.report_jam_p else JAM_KEYS) + (() if scenario.radio.radio_status else ("RADIO_STATUS",))
        self.streams = StreamTable(self.world.n, silent=silent)
        home = Home(scenario.home.lat, scenario.home.lon, 0.0)
        r = scenario.radio
        radio = RadioSettings(r.measurement, r.window_packets, r.lognormal_sigma, scenario.link_budget())
        self.vehicles = [
            Vehicle(i, self.world, home, self.streams, JammedLink(scenario.seed, i + 1, radio), scenario.home.alt_m,
                    autopilot or scenario.swarm.autopilot_of(i))
            for i in range(self.world.n)
        ]
        self.signing = signing
        if signing is not None:
            for v in self.vehicles:
                v.enable_signing(signing, time.time())
        self.recorder = TruthRecorder(self.world, law, scenario.world.p_tau, scenario.world.comm_range_m)
        self.socks = _bind_all(host, base_port, self.world.n)
        self.ports = [s.getsockname()[1] for s in self.socks]
        self.error: BaseException | None = None
        self._lock = threading.Lock()
        self._stop = threading.Event()
        self._t = 0.0
        self._clock: SimClock | None = None
        self._timed: set[int] = set()  # vehicles holding at a waypoint for a while
        self._uploading: set[int] = set()  # vehicles with a mission transfer (and its timer) running
        self._turns = 0

    # --- public ----------------------------------------------------------------------
    def now(self) -> float:
        """Simulated seconds since serving started (0 before)."""
        return self._clock.now() if self._clock is not None else 0.0

    def truth(self) -> dict[str, Any]:
        """The ground-truth document now (``truth.py``), consistent with one world step."""
        with self._lock:
            doc = self.recorder.document(self.world, [v.ap for v in self.vehicles], self._t)
            doc["counters"] = self._counters()
            return doc

    def counters(self) -> dict[str, Any]:
        """Dropped and refused input: ``{"total": {kind: n}, "vehicles": {"<sysid>": {kind: n}}}``.

        Kinds are ``sitl_stub.vehicle.COUNTER_NAMES`` (``datagrams`` counts every one read).
        """
        with self._lock:
            return self._counters()

    def _counters(self) -> dict[str, Any]:
        per = {str(v.sysid): v.counters() for v in self.vehicles}
        total: Counter[str] = Counter()
        for c in per.values():
            total.update(c)
        return {"total": {k: int(total[k]) for k in COUNTER_NAMES}, "vehicles": per}

    def stop(self) -> None:
        """Ask ``serve`` to return (thread- and signal-safe)."""
        self._stop.set()

    def close(self) -> None:
        """Close every socket."""
        for s in self.socks:
            s.close()

    def serve(self, duration_s: float | None = None) -> None:
        """Serve until ``stop()`` or ``duration_s`` simulated seconds; writes the truth file at exit."""
        self._clock = SimClock(self.speed)
        sel = selectors.DefaultSelector()
        for i, s in enumerate(self.socks):
            sel.register(s, selectors.EVENT_READ, i)
        next_truth, next_progress, last_write = 0.0, 0.0, -math.inf
        try:
            while not self._stop.is_set():
                events = sel.select(self._wait(self._clock.now()))
                wall, now = time.monotonic(), self._clock.now()
                with self._lock:
                    self._turn([k.data for k, _ in events], now, wall)
                if now >= next_truth and wall - last_write >= MIN_WALL_S:
                    self._write_truth()
                    next_truth, last_write = math.floor(now) + 1.0, wall
                if now >= next_progress:
                    self._say(now)
                    next_progress = (math.floor(now / PROGRESS_PERIOD_S) + 1) * PROGRESS_PERIOD_S
                if duration_s is not None and now >= duration_s:
                    break
        except BaseException as e:  # surfaced to run()'s caller; the CLI prints it
            self.error = e
            raise
        finally:
            sel.close()
            self._write_truth()
            self._say(self._t, final=True)
            if self.progress is not None:
                self.progress(counters_line(self.counters()))

    # --- one turn --------------------------------------------------------------------
    def _turn(self, readable: list[int], now: float, wall: float) -> None:
        if self.signing is not None:
            unix = time.time()
            for v in self.vehicles:
                v.advance_signing(unix)
        if now - self._t >= STEP_MIN_S:
            self._advance(now)
        self._turns += 1
        if readable:
            k = self._turns % len(readable)
            deadline = time.thread_time() + RECV_BUDGET_S
            for i in readable[k:] + readable[:k]:
                if not self._receive(i, now, wall, deadline):
                    break
        self._mission_timers(wall)
        self._telemetry(now)

    def _wait(self, now: float) -> float:
        due = (self.streams.next_time() - now) / self.speed
        return min(max(due, WAIT_MIN_S), WAIT_MAX_S)

    def _advance(self, now: float) -> None:
        steps = max(1, math.ceil((now - self._t) / STEP_MAX_S - 1e-9))
        dt = (now - self._t) / steps
        for _ in range(steps):
            self._t += dt
            self._apply(self.world.step(dt, self._t), self._t)
            self.recorder.observe(self.world, self._t)

    def _apply(self, ev: StepEvents, t: float) -> None:
        touched: set[int] = set()
        for i in ev.jammed.tolist():
            self.vehicles[i].link.dead = True
        for i in ev.arrived.tolist():
            self.vehicles[i].ap.on_arrived(t)
            touched.add(i)
        for i in ev.landed.tolist():
            self.vehicles[i].ap.on_landed(t)
            touched.add(i)
        for i in list(self._timed | touched):
            ap = self.vehicles[i].ap
            ap.tick(t)
            if ap.wait_until is None:
                self._timed.discard(i)
            else:
                self._timed.add(i)
            touched.add(i)
        for i in touched:
            v = self.vehicles[i]
            for msg in v.drain():
                self._send(v, msg)

    def _receive(self, i: int, now: float, wall: float, deadline: float) -> bool:
        """Read and handle up to RECV_BURST datagrams of vehicle ``i``, the first whatever the time; False
        once past ``deadline`` (the thread's CPU time, ``time.thread_time``)."""
        v, sock = self.vehicles[i], self.socks[i]
        for n in range(RECV_BURST):
            if n and time.thread_time() > deadline:
                return False
            try:
                data, addr = sock.recvfrom(65535)
            except OSError:  # nothing left (BlockingIOError), or a socket error: next turn
                return True
            v.counts["datagrams"] += 1
            p = float(self.world.p_true[i])
            if not v.link.passes_in(p):
                continue
            msgs = v.parse(data)
            if not msgs:
                continue
            if v.claims_peer(msgs):
                v.peer = addr
            elif v.require_signing:
                continue  # only signing-exempt frames (RADIO_STATUS): nothing to answer
            for m in msgs:
                for out in v.handle(m, now, wall):
                    self._send(v, out)
            if v.ap.wait_until is not None:  # a command set a timer (PX4: the auto-disarm)
                self._timed.add(i)
            if v.mission.next_timer() is not None:
                self._uploading.add(i)
        return True

    def _mission_timers(self, wall: float) -> None:
        for i in list(self._uploading):
            v = self.vehicles[i]
            due = v.mission.next_timer()
            if due is None:
                self._uploading.discard(i)
            elif wall >= due:
                for out in v.mission_timer(wall):
                    self._send(v, out)

    def _telemetry(self, now: float) -> None:
        for i, c in self.streams.due(now):
            v = self.vehicles[i]
            if v.peer is None or v.link.dead:
                continue
            if not v.link.passes_out(float(self.world.p_true[i])):
                v.skip_seq()
                continue
            self._sendto(i, v.encode(BUILDERS[c](v, now)), v.peer)

    def _send(self, v: Vehicle, msg: Any) -> None:
        if v.peer is None or v.link.dead:
            return
        if not v.link.passes_out(float(self.world.p_true[v.i])):
            v.skip_seq()
            return
        self._sendto(v.i, v.encode(msg), v.peer)

    def _sendto(self, i: int, buf: bytes, addr: tuple[str, int]) -> None:
        try:
            self.socks[i].sendto(buf, addr)
        except OSError:
            pass  # a full buffer or a vanished peer loses the packet, as a radio would

    # --- output ----------------------------------------------------------------------
    def _write_truth(self) -> None:
        if self.truth_out is not None:
            write_atomic(self.truth_out, self.truth())

    def _say(self, now: float, final: bool = False) -> None:
        if self.progress is not None:
            with self._lock:
                self.progress(progress_line(self, now, final))


def progress_line(stub: Stub, now: float, final: bool = False) -> str:
    """One line: how many vehicles are armed/airborne/jammed, and where the first few are."""
    w = stub.world
    head = (f"sitl t={now:7.1f}s{' (end)' if final else ''}  {w.n} vehicles: {int(w.powered.sum())} armed, "
            f"{int(w.airborne().sum())} airborne, {int(w.jammed.sum())} jammed, "
            f"{sum(v.peer is not None for v in stub.vehicles)} linked")
    where = [f"{v.sysid}:({w.pos[v.i, 0]:.0f},{w.pos[v.i, 1]:.0f},{w.alt[v.i]:.0f}m {MODE_NAMES.get(v.ap.mode, '?')})"
             for v in stub.vehicles[:6]]
    more = f" +{w.n - 6} more" if w.n > 6 else ""
    return f"{head} | {' '.join(where)}{more}"


def counters_line(counters: dict[str, Any]) -> str:
    """One line of the total counters that are not zero (``Stub.counters()``)."""
    nonzero = [f"{k}={n}" for k, n in counters["total"].items() if n]
    return "sitl counters: " + (" ".join(nonzero) if nonzero else "none")


def _bind_all(host: str, base_port: int, n: int) -> list[socket.socket]:
    """One non-blocking UDP socket per vehicle on consecutive ports (base 0: any free ports)."""
    socks: list[socket.socket] = []
    try:
        for i in range(n):
            port = 0 if base_port == 0 else base_port + i
            s = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
            socks.append(s)
            try:
                s.bind((host, port))
            except OSError as e:
                if e.errno in (errno.EADDRINUSE, errno.EACCES):
                    raise PortInUseError(e.errno, f"UDP port {host}:{port} (vehicle {i + 1}) is in use") from None
                raise
            s.setblocking(False)
    except BaseException:
        for s in socks:
            s.close()
        raise
    return socks


@contextmanager
def run(scenario: Scenario | None = None, base_port: int = 14540, speed: float = 1.0, host: str = "127.0.0.1",
        truth_out: str | Path | None = None, duration_s: float | None = None,
        progress: Callable[[str], None] | None = None, signing: SigningConfig | None = None,
        autopilot: str | None = None) -> Iterator[Stub]:
    """Serve the stub in a background thread: ``with run(scenario, base_port=..., speed=...) as stub:``.

    ``stub.ports`` are the vehicles' UDP ports, ``stub.truth()`` the ground truth,
    ``stub.now()`` the simulated time, ``stub.counters()`` the dropped input. With
    ``signing`` every vehicle signs what it sends (and may require signatures).
    ``autopilot`` ("ardupilot" or "px4") makes every vehicle that autopilot (its modes, take-off
    and mission protocol rules) whatever the scenario's ``swarm.autopilot`` says; None keeps the scenario's.
    Raises ``PortInUseError`` if a port is taken.
    """
    stub = Stub(scenario if scenario is not None else Scenario(), base_port, speed, host, truth_out, progress,
                signing, autopilot)
    thread = threading.Thread(target=_serve_quietly, args=(stub, duration_s), name="sitl-stub", daemon=True)
    thread.start()
    try:
        yield stub
    finally:
        stub.stop()
        thread.join(timeout=10.0)
        stub.close()
    if stub.error is not None:
        raise RuntimeError(f"the stub's loop failed: {stub.error!r}") from stub.error


def _serve_quietly(stub: Stub, duration_s: float | None) -> None:
    try:
        stub.serve(duration_s)
    except BaseException:
        pass  # kept in stub.error and re-raised by run()
