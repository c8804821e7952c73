"""The speed keeper: the cruise each vehicle is told, and the one it really flies, sans-IO.

The GCS plans for its own cruise (``speed_mps`` of the config); a vehicle flies its own
default until told otherwise (ArduCopter ``WPNAV_SPEED``, 10 m/s by default), and a vehicle
faster than planned flies through the reaction distance the zones were grown by. So:

- **Told.** Every vehicle is sent MAV_CMD_DO_CHANGE_SPEED (param1 1 = ground speed, param2
  m/s, param3 -1 = throttle unchanged) as COMMAND_LONG with ACK and resends each time it is
  seen entering a mode that flies (AUTO, GUIDED: its take-off, a reposition, every AUTO
  after them), and to every vehicle when the swarm's cruise changes (a caution,
  ``gcs.control.caution``; one that gives each vehicle its own speed tells those whose
  speed changed, or that have not taken it). Each entry, because ArduCopter forgets the speed on entering
  AUTO (``ModeAuto::init`` resets ``desired_speed_override``; ``docs/sources/speed.md``),
  and PX4 resets its cruising speed on take-off and reposition commands. An entry this GCS
  made (an ACCEPTED DO_REPOSITION, DO_SET_MODE to AUTO or GUIDED, MISSION_START) is told at
  its ACK, not at the next heartbeat (``_entered``); a DO_REPOSITION carries the speed in its
  param 1 as well (``told_speed``, ``gcs.fleet.uploader``), which PX4 flies.
- **Measured.** Ground speed from GLOBAL_POSITION_INT (vx, vy) and VFR_HUD (groundspeed),
  only while the vehicle flies in AUTO or GUIDED: the cruise is the largest median-of-three
  over the last ``WINDOW_S`` vehicle seconds (a vehicle slows at each waypoint; one bad
  sample is not its speed).
- **Planned with.** ``plan_speed()``: the larger of the speed told and the fastest vehicle
  measured; the service grows the zones by the distance flown at it in one cycle.
- **Held to it.** A vehicle measured more than ``FAST_SHARE`` faster than told, ``SETTLE_S``
  after it accepted (or, unanswered, was sent) the speed, is alerted and told again (pauses doubling from ``RETRY_S`` to
  ``RETRY_MAX_S`` while it stays fast); a refusal or no answer is alerted likewise. So is one that flies
  more than ``FAST_SHARE`` slower than told for ``FAST_SPAN_S`` while moving (never below ``MOVING_MPS``:
  one holding a point, arrived or repositioned, is not held to its cruise) and steadily (within
  ``STEADY_SHARE`` of the speed told: a vehicle braking for a sharp corner and speeding up again spends
  2-3 s at 1-4 m/s told 5, and was told again; CI, the paper swarm as PX4 on a loaded machine). A COMMAND_ACK names the
  command, not its parameters: where a caution's slow-down was superseded in flight by the end of the
  caution, the slow-down's ACK was taken for the new speed's, the new one was lost on the jammed link,
  and the vehicle crawled at 1.2 m/s to the end of the flight while the GCS believed it at 5 m/s
  (sweep seed 2, scenario 2006: it never reached its slot).

With ``enabled`` False (config ``command_speed``) nothing is sent: the vehicles fly their own
cruise, which is measured and planned with all the same. Times: ``now`` wall s; samples in
vehicle s.
"""
from __future__ import annotations

import math
import statistics
from collections import deque
from collections.abc import Callable
from typing import Any

from gcs.fleet.autopilot import Autopilot
from gcs.fleet.events import SpeedNotSet, SpeedSet, SpeedTooFast
from gcs.fleet.machine import Out, earliest
from gcs.fleet.one_command import LinkQuality, OneCommand, command_timeouts
from gcs.protocol.command import CommandAccepted, CommandFailed, result_name
from gcs.protocol.mission_types import DIALECT as M

WINDOW_S = 3.0  # vehicle s of speed samples the measured cruise is taken from
FAST_SHARE = 1.2  # measured faster than told by more than this share: alert, tell again
FAST_SPAN_S = 2.0  # vehicle s a vehicle must fly too fast before it is told again
SETTLE_S = 3.0  # vehicle s after a vehicle was told before it is held to it (it decelerates)
MOVING_MPS = 0.5  # a vehicle slower than this at any sample of the span is holding a point: not held to its cruise
# a vehicle held to its cruise for flying slow flies steadily slow: the span's fastest and slowest (medians of
# three) within this share of the speed told. One slowing for a corner and speeding up again is not.
STEADY_SHARE = 0.1
RETRY_S = 2.0  # wall s before a vehicle still too fast, or that refused, is told again
RETRY_MAX_S = 16.0  # ... doubling up to this
MAX_ALERTS = 32
GROUND_SPEED = 1.0  # DO_CHANGE_SPEED param1: SPEED_TYPE_GROUNDSPEED


class SpeedTrack:
    """One vehicle's ground-speed samples while it flies (vehicle s, m/s)."""

    def __init__(self) -> None:
        self.samples: deque[tuple[float, float]] = deque(maxlen=64)

    def add(self, t_s: float, speed: float) -> None:
        if not math.isfinite(speed) or speed < 0:
            return
        if self.samples and t_s < self.samples[-1][0]:
            self.samples.clear()  # a restart
        self.samples.append((t_s, speed))
        while self.samples and self.samples[0][0] < t_s - WINDOW_S:
            self.samples.popleft()

    def cruise(self, since_s: float = -math.inf) -> float | None:
        """The measured cruise: the largest median of three samples in a row (None: too few)."""
        s = [v for t, v in self.samples if t >= since_s]
        if len(s) < 3:
            return None
        return max(statistics.median(s[i:i + 3]) for i in range(len(s) - 2))

    def sustained(self, since_s: float) -> float | None:
        """The slowest median of three samples in a row since ``since_s``, once those samples
        span ``FAST_SPAN_S`` (None before): a vehicle is held to its speed only when it has
        flown too fast for that long, not for the second between an autopilot forgetting the
        speed on a mode change (ArduCopter) and the heartbeat that tells the GCS so; and held
        to it for flying too slow only while this stays above ``MOVING_MPS`` (it kept moving)."""
        s = [(t, v) for t, v in self.samples if t >= since_s]
        if len(s) < 3 or s[-1][0] - s[0][0] < FAST_SPAN_S:
            return None
        vs = [v for _, v in s]
        return min(statistics.median(vs[i:i + 3]) for i in range(len(vs) - 2))


class SpeedKeeper:
    """What every vehicle is told to cruise at and what it flies (module doc)."""

    def __init__(self, planned_mps: float, autopilot_of: Callable[[int], Autopilot], own: tuple[int, int] = (255, 190),
                 link_quality: LinkQuality | None = None, enabled: bool = True,
                 asked_mode: Callable[[int], int | None] | None = None) -> None:
        self.planned_mps = planned_mps
        # sysid -> the custom mode of the last DO_SET_MODE this GCS made for it (``ModeKeeper.asked``)
        self.asked_mode = asked_mode or (lambda sysid: None)
        self.target_mps = planned_mps  # what the swarm is told now (the least, where each vehicle has its own)
        self.target_of: dict[int, float] = {}  # sysid -> its own speed, where a caution gives each one
        self.why = "the planned cruise"
        self.autopilot_of = autopilot_of
        self.own = own
        self.link_quality = link_quality or (lambda sysid: (0.1, 0.0))
        self.enabled = enabled
        self.tracks: dict[int, SpeedTrack] = {}
        self.commands: dict[int, tuple[OneCommand, float, str]] = {}  # sysid -> (command, speed, why)
        self.told: dict[int, float] = {}  # sysid -> speed it accepted
        self.told_t: dict[int, float] = {}  # sysid -> vehicle s it was last told
        self.retry_at: dict[int, float] = {}  # sysid -> wall s before which it is not told again for being fast
        self.tries: dict[int, int] = {}  # sysid -> tellings in a row that did not take
        self.modes: dict[int, int] = {}  # sysid -> custom mode last seen
        self.acked: dict[int, int] = {}  # sysid -> the mode an ACK said it entered, told then, not yet in a heartbeat
        self.t_s: dict[int, float] = {}  # sysid -> its newest vehicle time seen
        self.alerts: deque[str] = deque(maxlen=MAX_ALERTS)
        self.counters = {"sent": 0, "accepted": 0, "failed": 0, "too_fast": 0, "too_slow": 0}
        self._events: list[Any] = []

    # ---- what the plan uses -------------------------------------------------------------
    def cruise(self, sysid: int) -> float | None:
        """Vehicle ``sysid``'s measured cruise (m/s; None: not measured yet)."""
        t = self.tracks.get(sysid)
        return t.cruise() if t is not None else None

    def plan_speed(self, sysids: list[int] | None = None) -> float:
        """The speed to plan with: the larger of the one told and the fastest measured (m/s)."""
        ids = self.tracks if sysids is None else sysids
        measured = [c for s in ids if (c := self.cruise(s)) is not None]
        return max([self.target_mps, *self.target_of.values(), *measured])

    def told_speed(self, sysid: int) -> float | None:
        """The ground speed vehicle ``sysid`` is to fly (m/s; None with speed commands off): what a
        command that sets its speed as it moves it says (DO_REPOSITION's param 1, ``gcs.fleet.uploader``)."""
        return self.target(sysid) if self.enabled else None

    def target(self, sysid: int) -> float:
        """The speed vehicle ``sysid`` is to fly now (m/s): its own, or the swarm's."""
        return self.target_of.get(sysid, self.target_mps)

    # ---- the machine -------------------------------------------------------------------
    def handle_message(self, sysid: int, comp: int, msg: Any, now: float, t_s: float, flying: bool) -> Out:
        """A message of vehicle ``sysid`` at vehicle time ``t_s``; ``flying``: it is in the air."""
        kind = msg.get_type()
        self.t_s[sysid] = max(self.t_s.get(sysid, t_s), t_s)
        if kind == "COMMAND_ACK":
            return self._on_ack(sysid, msg, now) + (self._entered(sysid, comp, msg, now, t_s) if flying else [])
        if kind == "HEARTBEAT":
            mode, was = int(msg.custom_mode), self.modes.get(sysid)
            self.modes[sysid] = mode
            if mode != was and self.acked.pop(sysid, None) == mode:
                return []  # the entry was told at its ACK (``_entered``)
            if flying and mode != was and self._moving(sysid, mode):
                return self._tell(sysid, comp, self.target(sysid), now, t_s, f"entered {self.autopilot_of(sysid).mode_name(mode)}")
            return []
        if not (flying and self._moving(sysid, self.modes.get(sysid))):
            return []
        if kind == "GLOBAL_POSITION_INT":
            speed = math.hypot(msg.vx, msg.vy) / 100.0
        elif kind == "VFR_HUD":
            speed = float(msg.groundspeed)
        else:
            return []
        track = self.tracks.setdefault(sysid, SpeedTrack())
        track.add(t_s, speed)
        since = self.told_t.get(sysid, -math.inf) + SETTLE_S
        slowest = track.sustained(since)  # both checks start from it: once per report
        if slowest is None:
            return []
        return self._check_fast(sysid, comp, now, t_s, slowest) or self._check_slow(sysid, comp, now, t_s, since, slowest)

    def handle_timer(self, now: float) -> Out:
        out: Out = []
        for sysid, (cmd, speed, why) in list(self.commands.items()):
            due = cmd.next_timer()
            if due is not None and now >= due:
                out += [(sysid, m) for m in cmd.handle_timer(now)]
                self._settle(sysid, now)
        return out

    def next_timer(self) -> float | None:
        return earliest(c for c, _, _ in self.commands.values())

    def poll_events(self) -> list[Any]:
        out, self._events = self._events, []
        return out

    def set_target(self, speed_mps: float | None, now: float, why: str, flying: list[tuple[int, int, float]],
                   per_vehicle: dict[int, float] | None = None) -> Out:
        """The swarm's cruise is now ``speed_mps`` (None: the planned one), or each vehicle's own
        (``per_vehicle``; one not in it flies ``speed_mps``): tell every vehicle of ``flying`` (sysid,
        comp, its vehicle time) whose speed changed (all of them for a swarm-wide one)."""
        was = {sysid: self.target(sysid) for sysid, _, _ in flying}
        self.target_mps = self.planned_mps if speed_mps is None else float(speed_mps)
        self.target_of = {k: float(v) for k, v in (per_vehicle or {}).items()}
        self.why = why
        out: Out = []
        for sysid, comp, t_s in flying:
            pending = self.commands.get(sysid)
            settled = self.told.get(sysid) == self.target(sysid) and (pending is None or pending[1] == self.target(sysid))
            if per_vehicle is not None and self.target(sysid) == was[sysid] and settled:
                continue  # told this speed already and took it (a failed telling is told again)
            self.tries.pop(sysid, None)
            out += self._tell(sysid, comp, self.target(sysid), now, t_s, why)
        return out

    # ---- internals ---------------------------------------------------------------------
    def _moving(self, sysid: int, mode: int | None) -> bool:
        ap = self.autopilot_of(sysid)
        return mode is not None and mode in (ap.auto, ap.guided)

    def _tell(self, sysid: int, comp: int, speed: float, now: float, t_s: float, why: str) -> Out:
        self.told_t[sysid] = t_s
        if not self.enabled:
            return []
        cmd = OneCommand(sysid, comp, M.MAV_CMD_DO_CHANGE_SPEED, [GROUND_SPEED, speed, -1.0, 0.0, 0.0, 0.0, 0.0],
                         *self.own, timeouts=command_timeouts(*self.link_quality(sysid)))
        self.commands[sysid] = (cmd, speed, why)
        self.counters["sent"] += 1
        return [(sysid, m) for m in cmd.start(now)] + self._settle(sysid, now)

    def _entered(self, sysid: int, comp: int, msg: Any, now: float, t_s: float) -> Out:
        """An ACCEPTED command addressed to this GCS that put the vehicle in a mode that flies: tell it the speed now,
        not at its next heartbeat (up to a second later, and a round trip more: ArduCopter meanwhile flew
        WPNAV_SPEED, and told 1.1 m/s under a caution, vehicles were measured at 4-7 m/s after each urgent
        re-plan, sinr sweep seed 1, 1010). DO_REPOSITION enters the guided mode (ArduCopter GUIDED; PX4 Hold,
        which flies the command's param 1: told at every such ACK, since a resent one may carry an older
        speed), DO_SET_MODE the mode this GCS last asked (``asked_mode``), MISSION_START AUTO. A vehicle
        already in that mode is not told again (ArduCopter's ``set_mode`` to the mode it is in changes
        nothing), nor at the heartbeat that then shows the entry."""
        if int(msg.result) != M.MAV_RESULT_ACCEPTED or not self._to_us(msg):
            return []
        ap = self.autopilot_of(sysid)
        cmd = int(msg.command)
        mode = {M.MAV_CMD_DO_REPOSITION: ap.guided, M.MAV_CMD_MISSION_START: ap.auto}.get(cmd)
        if cmd == M.MAV_CMD_DO_SET_MODE:
            mode = self.asked_mode(sysid)
        # PX4 flies a reposition at its param 1, which a resent or late one may carry from before a caution
        again = cmd == M.MAV_CMD_DO_REPOSITION and ap.px4_packing
        known = self.acked.get(sysid, self.modes.get(sysid))
        if mode is None or (mode == known and not again) or not self._moving(sysid, mode):
            return []
        # the heartbeats' ``self.modes`` stays theirs: the entry an ACK told is noted beside it, and the next
        # heartbeat that shows it is not told again (one that shows another mode is, as ever)
        self.acked[sysid] = mode
        return self._tell(sysid, comp, self.target(sysid), now, t_s, f"entered {ap.mode_name(mode)}")

    def _to_us(self, msg: Any) -> bool:
        """Is this COMMAND_ACK addressed to this GCS (ArduPilot and PX4 fill its target_system and
        target_component with the sender's; 0 where an older one leaves them)?"""
        ts, tc = int(getattr(msg, "target_system", 0) or 0), int(getattr(msg, "target_component", 0) or 0)
        return ts in (0, self.own[0]) and tc in (0, self.own[1])

    def _on_ack(self, sysid: int, msg: Any, now: float) -> Out:
        entry = self.commands.get(sysid)
        if entry is None or int(msg.command) != M.MAV_CMD_DO_CHANGE_SPEED:
            return []
        return [(sysid, m) for m in entry[0].handle_message(msg, now)] + self._settle(sysid, now)

    def _settle(self, sysid: int, now: float) -> Out:
        cmd, speed, why = self.commands[sysid]
        for ev in cmd.poll_events():
            del self.commands[sysid]
            if isinstance(ev, CommandAccepted):
                self.counters["accepted"] += 1
                self.told[sysid] = speed
                self.told_t[sysid] = self.t_s.get(sysid, self.told_t.get(sysid, 0.0))  # it slows from now
                self._events.append(SpeedSet(sysid, speed, why, self.cruise(sysid), ev.retries, ev.elapsed_s))
            elif isinstance(ev, CommandFailed):
                self.counters["failed"] += 1
                self._backoff(sysid, now)
                self._alert(f"sysid {sysid}: DO_CHANGE_SPEED {speed:.1f} m/s not set: {result_name(ev.result)}; "
                            f"planned at its measured speed")
                self._events.append(SpeedNotSet(sysid, speed, ev.reason, ev.result))
            break
        return []

    def _backoff(self, sysid: int, now: float) -> None:
        n = self.tries[sysid] = self.tries.get(sysid, 0) + 1
        self.retry_at[sysid] = now + min(RETRY_S * 2 ** (n - 1), RETRY_MAX_S)

    def _check_fast(self, sysid: int, comp: int, now: float, t_s: float, cruise: float) -> Out:
        """Told again where even its slowest since it settled (``cruise``, ``SpeedTrack.sustained``) is too fast."""
        told = self.target(sysid)
        if cruise <= FAST_SHARE * told or now < self.retry_at.get(sysid, -math.inf) or sysid in self.commands:
            return []
        self.counters["too_fast"] += 1
        self._backoff(sysid, now)
        # said and planned at its measured cruise (the fastest it flew lately, what ``plan_speed`` takes), not
        # at the slowest speed of the span that proved it too fast: that may still be in its acceleration
        flies = self.cruise(sysid) or cruise
        self._events.append(SpeedTooFast(sysid, flies, told))
        again = "told again" if self.enabled else "speed commands are off (command_speed)"
        self._alert(f"sysid {sysid}: flies {flies:.1f} m/s, told {told:.1f} m/s: {again}; planned at {flies:.1f} m/s")
        return self._tell(sysid, comp, told, now, t_s, f"measured {flies:.1f} m/s")

    def _check_slow(self, sysid: int, comp: int, now: float, t_s: float, since: float, slowest: float) -> Out:
        """Told again where it flies more than ``FAST_SHARE`` slower than told for ``FAST_SPAN_S``, moving
        throughout (``slowest`` since ``since`` at least ``MOVING_MPS``) and steadily (``STEADY_SHARE``;
        module doc, "Held to it")."""
        told = self.target(sysid)
        if (not self.enabled or slowest < MOVING_MPS or slowest * FAST_SHARE >= told or sysid in self.commands
                or now < self.retry_at.get(sysid, -math.inf)):
            return []  # the slowest at its speed: so was the fastest (the usual case, decided without it)
        fastest = self.tracks[sysid].cruise(since)
        if fastest is None or fastest * FAST_SHARE >= told or fastest - slowest > STEADY_SHARE * told:
            return []  # at its speed somewhere in the span, or changing speed: a turn, not a cruise
        self.counters["too_slow"] += 1
        self._backoff(sysid, now)
        self._alert(f"sysid {sysid}: flies {fastest:.1f} m/s, told {told:.1f} m/s: told again")
        return self._tell(sysid, comp, told, now, t_s, f"measured {fastest:.1f} m/s")

    def _alert(self, text: str) -> None:
        if text not in self.alerts:
            self.alerts.append(text)
