"""Getting each vehicle into the air, sans-IO: streams, GUIDED, arm, takeoff, then ready.

The ArduPilot-like sequence per vehicle (issue 4): ``REQUEST_DATA_STREAM`` (for
autopilots that need it), mode GUIDED, arm, takeoff to the flight altitude; then, while
it climbs, the telemetry rates (``SET_MESSAGE_INTERVAL``; streams the GCS never reads
are switched off) and ``AUTOPILOT_VERSION`` (its uid tells duplicate sysids apart); ready
when it is nearly at altitude. Every command goes through the protocol package's
``CommandSender`` (ACK matched on sysid, compid and command) with timeouts sized from
the vehicle's link (``command_timeouts``: a vehicle starting near a jammer loses frames,
and fast resends get a one-frame command through where patience does not); the
required steps are retried after a pause when they fail, the optional ones are not (the
GUIDED step is a mode command: the mode keeper, ``gcs.fleet.modes``, makes it and owns
its tries, ``TAKEOFF_RETRY``, the same five a second apart). A
vehicle that is already flying (the GCS restarted) is ready at once. Whether it flies is
decided from what the vehicle says, not from what the GCS has not heard yet: a sequence
starts ``waiting`` (only the stream request goes out, again each second) until a
HEARTBEAT says disarmed (on the ground), or a HEARTBEAT and a position report are both
in (armed: airborne once near the flight altitude). Which modes and altitudes it is told
are its autopilot's (``ModeKeeper.autopilot_of``): ArduPilot GUIDED, then NAV_TAKEOFF to
the altitude above home; PX4 AUTO.LOITER (Hold: a mode it may arm in, where AUTO.MISSION
without a mission refuses), then NAV_TAKEOFF with param 7 AMSL (home's AMSL from the
position report, so a PX4 sequence waits for one) and NaN yaw and position (here). A
vehicle whose autopilot is neither is not taken off: the sequence fails with an alert.
Times are wall seconds (``now``); the altitude check uses the telemetry.
"""
from __future__ import annotations

import math
from collections import deque
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

from gcs.fleet.events import ModeNotSet, ModeSet, TakeoffFailed
from gcs.fleet.machine import Out
from gcs.fleet.modes import TAKEOFF_RETRY, ModeKeeper
from gcs.fleet.one_command import LinkQuality, OneCommand, command_timeouts
from gcs.protocol.command import CommandAccepted
from gcs.protocol.mission_types import DIALECT as M

# A required step that failed is tried again after this pause (s, wall), this many times
# (the GUIDED step's tries: gcs.fleet.modes.TAKEOFF_RETRY).
STEP_RETRY_S = 1.0
STEP_ATTEMPTS = 5
# Ready once this share of the flight altitude is reached.
READY_ALT_SHARE = 0.9
# A vehicle whose state is not known yet gets the stream request again this often (s, wall).
WAIT_RESEND_S = 1.0
ARMED_FLAG = M.MAV_MODE_FLAG_SAFETY_ARMED
# Messages whose rates we ask for: (message id, rate in Hz or None for the config's rate).
STREAMS: tuple[tuple[int, float | None], ...] = (
    (M.MAVLINK_MSG_ID_GLOBAL_POSITION_INT, None),
    (M.MAVLINK_MSG_ID_HEARTBEAT, 1.0),
    (M.MAVLINK_MSG_ID_MISSION_CURRENT, 2.0),
    (M.MAVLINK_MSG_ID_SYS_STATUS, 1.0),
    # not read by the GCS, but a .tlog replay's HUD and GPS status need them (issue 18)
    (M.MAVLINK_MSG_ID_GPS_RAW_INT, 2.0),
    (M.MAVLINK_MSG_ID_ATTITUDE, 1.0),
    (M.MAVLINK_MSG_ID_VFR_HUD, 1.0),
)
# Streams an autopilot sends by default that the GCS never reads: switched off
# (interval -1), about half of the traffic at the stub's defaults, so the GCS's one
# thread spends its time on what it uses (at --speed 10 every stream is 10x as dense).
UNUSED_STREAMS: tuple[int, ...] = (
    M.MAVLINK_MSG_ID_LOCAL_POSITION_NED,
)



@dataclass
class _Step:
    name: str
    command: int
    params: tuple[float, ...]
    required: bool
    attempts: int = 0
    mode: int | None = None  # a mode change: made and retried by the mode keeper


@dataclass
class _Sequence:
    sysid: int
    comp: int
    steps: deque[_Step]
    running: Any = None
    step: _Step | None = None
    wait_until: float | None = None
    phase: str = "waiting"  # waiting | starting | climbing | ready | failed
    sent_at: float | None = None
    armed: bool | None = None  # from its first HEARTBEAT (None: none heard yet)
    alt_m: float | None = None  # from its first position report (m above home)
    ground_amsl_m: float = 0.0  # home's AMSL altitude, from its position reports (m)
    airborne: bool | None = None  # what it was found doing: decided once, when the sequence starts


class Flight:
    """The take-off sequence of every vehicle."""

    def __init__(self, alt_m: float, telemetry_hz: float = 10.0, own_system: int = 255, own_component: int = 190,
                 link_quality: LinkQuality | None = None,
                 modes: ModeKeeper | None = None, alt_of: Callable[[int], float] | None = None) -> None:
        self.alt_of = alt_of or (lambda sysid: alt_m)  # each vehicle's flight altitude (its layer; default: all at alt_m)
        self.telemetry_hz = telemetry_hz
        self.own = (own_system, own_component)
        # (RTT s, loss share) of a vehicle's link: command timeouts are sized from it
        self.link_quality = link_quality or (lambda sysid: (0.1, 0.0))
        self.modes = modes or ModeKeeper(own_system=own_system, own_component=own_component,
                                         link_quality=self.link_quality)
        self.seqs: dict[int, _Sequence] = {}
        self.alerts: list[str] = []
        self._events: list[TakeoffFailed] = []

    def add(self, sysid: int, now: float, comp: int = 1) -> Out:
        """Take on a newly found vehicle; returns the messages to send (the stream request).

        The take-off sequence starts once its state is known (``handle_message``)."""
        if sysid in self.seqs:
            return []
        seq = self.seqs[sysid] = _Sequence(sysid, comp, deque())
        seq.wait_until = now + WAIT_RESEND_S
        return [(sysid, self._data_stream_request(sysid, comp))]

    def reset(self, sysid: int) -> None:
        """Forget a vehicle's sequence (it restarted): ``add`` takes it on afresh."""
        self.seqs.pop(sysid, None)

    def found_airborne(self, sysid: int) -> bool | None:
        """Was the vehicle flying when it was found? None until that is known."""
        seq = self.seqs.get(sysid)
        return seq.airborne if seq is not None else None

    def _observe(self, seq: _Sequence, msg: Any, now: float) -> Out:
        """A waiting sequence learns the vehicle's state; starts once it is known."""
        kind = msg.get_type()
        if kind == "HEARTBEAT" and seq.armed is None:
            seq.armed = bool(msg.base_mode & ARMED_FLAG)
        elif kind == "GLOBAL_POSITION_INT" and seq.alt_m is None:
            alt = msg.relative_alt / 1000.0
            seq.alt_m = alt if math.isfinite(alt) else 0.0
            seq.ground_amsl_m = (msg.alt - msg.relative_alt) / 1000.0
        ap = self.modes.autopilot_of(seq.sysid)
        if seq.armed is None or ((seq.armed or ap.amsl) and seq.alt_m is None):
            return []
        if not self.modes.flown(seq.sysid):
            return self._refuse(seq)
        seq.airborne = bool(seq.armed and (seq.alt_m or 0.0) >= READY_ALT_SHARE * self.alt_of(seq.sysid))
        seq.steps = deque(self._steps(seq))
        # flying already: the optional requests need not hold it up (as after a take-off)
        seq.phase, seq.wait_until = ("climbing" if seq.airborne else "starting"), None
        return self._next(seq, now)

    def _refuse(self, seq: _Sequence) -> Out:
        """A vehicle of an autopilot the GCS has no personality for: not flown, said once."""
        seq.phase, seq.wait_until = "failed", None
        kind = self.modes.kind_of(seq.sysid) if self.modes.kind_of is not None else None
        reason = f"autopilot {kind} (MAV_AUTOPILOT_*) is neither ArduPilot (3) nor PX4 (12): not flown"
        self.alerts.append(f"sysid {seq.sysid}: {reason}")
        self._events.append(TakeoffFailed(seq.sysid, "autopilot", 0, reason))
        return []

    def _steps(self, seq: _Sequence) -> list[_Step]:
        """Take-off first (the climb takes seconds, the optional requests go meanwhile)."""
        steps: list[_Step] = []
        ap = self.modes.autopilot_of(seq.sysid)
        if not seq.airborne:
            alt = ap.command_alt(self.alt_of(seq.sysid), seq.ground_amsl_m)
            where = (math.nan, math.nan, math.nan) if ap.amsl else (0.0, 0.0, 0.0)  # PX4: yaw, here
            steps += [
                _Step("guided", M.MAV_CMD_DO_SET_MODE, (), True, mode=ap.guided),
                _Step("arm", M.MAV_CMD_COMPONENT_ARM_DISARM, (1.0,), True),
                _Step("takeoff", M.MAV_CMD_NAV_TAKEOFF, (0, 0, 0, *where, alt), True),
            ]
        steps += [
            _Step("rate", M.MAV_CMD_SET_MESSAGE_INTERVAL, (float(mid), 1e6 / (hz or self.telemetry_hz)), False)
            for mid, hz in STREAMS
        ]
        steps += [_Step("rate", M.MAV_CMD_SET_MESSAGE_INTERVAL, (float(mid), -1.0), False) for mid in UNUSED_STREAMS]
        steps.append(_Step("version", M.MAV_CMD_REQUEST_MESSAGE, (float(M.MAVLINK_MSG_ID_AUTOPILOT_VERSION),), False))
        return steps

    def _data_stream_request(self, sysid: int, comp: int) -> Any:
        return M.MAVLink_request_data_stream_message(sysid, comp, M.MAV_DATA_STREAM_ALL, int(self.telemetry_hz), 1)

    # ---- I/O entry points ---------------------------------------------------------
    def handle_message(self, sysid: int, msg: Any, now: float) -> Out:
        seq = self.seqs.get(sysid)
        if seq is not None and seq.phase == "waiting":
            return self._observe(seq, msg, now)
        if seq is None or seq.running is None:
            return []
        out = [(sysid, m) for m in seq.running.handle_message(msg, now)]
        return out + self._collect(seq, now)

    def handle_timer(self, now: float) -> Out:
        out: Out = []
        for seq in self.seqs.values():
            if seq.running is not None:
                due = seq.running.next_timer()
                if due is not None and now >= due:
                    out += [(seq.sysid, m) for m in seq.running.handle_timer(now)]
                    out += self._collect(seq, now)
            elif seq.wait_until is not None and now >= seq.wait_until and seq.phase == "waiting":
                seq.wait_until = now + WAIT_RESEND_S
                out.append((seq.sysid, self._data_stream_request(seq.sysid, seq.comp)))
            elif seq.wait_until is not None and now >= seq.wait_until:
                seq.wait_until = None
                out += self._next(seq, now)
        return out

    def next_timer(self) -> float | None:
        times = []
        for seq in self.seqs.values():
            t = seq.running.next_timer() if seq.running is not None else seq.wait_until
            if t is not None:
                times.append(t)
        return min(times, default=None)

    def poll_events(self) -> list[TakeoffFailed]:
        """Take-offs given up since the last call (each is also an alert)."""
        out, self._events = self._events, []
        return out

    def update(self, sysid: int, alt_m: float, armed: bool) -> None:
        """Telemetry: a climbing vehicle near the flight altitude is ready."""
        seq = self.seqs.get(sysid)
        if seq is not None and seq.phase == "climbing" and armed and alt_m >= READY_ALT_SHARE * self.alt_of(sysid):
            seq.phase = "ready"

    def ready(self, sysid: int) -> bool:
        seq = self.seqs.get(sysid)
        return seq is not None and seq.phase == "ready"

    def phase(self, sysid: int) -> str:
        seq = self.seqs.get(sysid)
        return seq.phase if seq is not None else "unknown"

    # ---- internals ----------------------------------------------------------------
    def _next(self, seq: _Sequence, now: float) -> Out:
        if not seq.steps:
            seq.running, seq.step = None, None
            if seq.phase == "starting":
                seq.phase = "climbing"
            return []
        step = seq.steps.popleft()
        step.attempts += 1
        p = list(step.params) + [0.0] * (7 - len(step.params))
        seq.step = step
        if step.mode is not None:
            seq.running = self.modes.command(seq.sysid, seq.comp, step.mode, TAKEOFF_RETRY)
        else:
            seq.running = OneCommand(seq.sysid, seq.comp, step.command, p, *self.own,
                                     timeouts=command_timeouts(*self.link_quality(seq.sysid)))
        seq.sent_at = now
        return [(seq.sysid, m) for m in seq.running.start(now)] + self._collect(seq, now)

    def _collect(self, seq: _Sequence, now: float) -> Out:
        if seq.running is None:
            return []
        out: Out = []
        for ev in seq.running.poll_events():
            out += self._on_event(seq, ev, now)
        return out

    def _on_event(self, seq: _Sequence, ev: Any, now: float) -> Out:
        step = seq.step
        seq.running = None
        ok = isinstance(ev, (CommandAccepted, ModeSet))
        if ok and step is not None and step.name == "takeoff" and seq.phase == "starting":
            seq.phase = "climbing"  # the optional requests that follow need not hold it up
        if ok or step is None or not step.required:
            return self._next(seq, now)
        attempts = ev.attempts if isinstance(ev, ModeNotSet) else step.attempts
        if isinstance(ev, ModeNotSet) or step.attempts >= STEP_ATTEMPTS:  # a mode step's tries are the keeper's
            seq.phase = "failed"
            reason = str(getattr(ev, "reason", ev))
            self.alerts.append(f"sysid {seq.sysid}: {step.name} failed {attempts} times: {reason}")
            self._events.append(TakeoffFailed(seq.sysid, step.name, attempts, reason))
            return []
        seq.steps.appendleft(step)
        if step.name == "takeoff":  # PX4 disarms 10 s after arming without a take-off: arm again first
            seq.steps.appendleft(_Step("arm", M.MAV_CMD_COMPONENT_ARM_DISARM, (1.0,), True))
        seq.wait_until = now + STEP_RETRY_S
        return []

