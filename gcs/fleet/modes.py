"""The mode keeper: the one owner of the hold flag and of every mode command, sans-IO.

Every MAV_CMD_DO_SET_MODE the GCS sends is made here (``ModeKeeper.command`` or
``ModeKeeper.set_mode``), with each vehicle's own autopilot's mode numbers
(``autopilot_of``: the personality its HEARTBEAT names, ``gcs.fleet.autopilot``; a mixed
swarm's PX4 and ArduPilot vehicles are each told in their own numbers) and its retries (``ModeRetry``): the take-off's GUIDED step (five tries a second apart),
the uploader's AUTO after an upload or for a vehicle left idle (three tries, pauses
doubling from 0.5 s), and the operator's LOITER (hold) and AUTO (resume). Before, each of
the take-off, the uploader and the operator commands kept its own tries and times.

A ``ModeCommand`` is one mode change with its tries, in the shape of a transfer
(``start``, ``handle_message``, ``handle_timer``, ``next_timer``, ``poll_events``); its
final event is ``ModeSet`` or ``ModeNotSet`` (``gcs.fleet.events``). The take-off and
the uploader run the ones they ask for as steps of their own sequences; the keeper runs
the operator's itself (``handle_message``/``handle_timer``), and those also end as soon
as the vehicle's heartbeat shows the mode (so they work where the ACKs are not seen).

The hold (issue 6): while ``held``, nothing the GCS does by itself may move a vehicle:
the controller plans no missions, the uploader sends no AUTO, MISSION_START or
reposition (``Uploader.on_hold``), and the station sends no "idle -> AUTO". A held
vehicle seen out of LOITER (an upload begun before the hold ended with AUTO, or another
ground station) is told LOITER again (``keep_held``), backing off from ``REASSERT_S`` to
``REASSERT_MAX_S``; each one that fails is an alert (``alerts``), not the end of it.
Times are wall seconds (``now``).
"""
from __future__ import annotations

import math
from collections import deque
from collections.abc import Callable, Iterable
from dataclasses import dataclass
from typing import Any

from gcs.fleet.autopilot import ARDUCOPTER, Autopilot, for_heartbeat
from gcs.fleet.events import ModeNotSet, ModeSet
from gcs.fleet.machine import Out, earliest, fire_due
from gcs.fleet.one_command import LinkQuality, OneCommand, command_timeouts
from gcs.protocol.command import CommandAccepted, CommandFailed, result_name
from gcs.protocol.mission_types import DIALECT as M

# A held vehicle seen out of LOITER this long after its last mode command is told again (s, wall).
REASSERT_S = 1.0
REASSERT_MAX_S = 8.0  # ... doubling per reassert that did not take, up to this


@dataclass(frozen=True)
class ModeRetry:
    """How often a mode command is tried (in all), and the pause before each new try (s, wall)."""

    attempts: int
    pause_s: float = 0.0
    pause_max_s: float = math.inf

    def pause(self, failed: int) -> float:
        """The pause after the ``failed``-th failed try: doubling from ``pause_s``."""
        return min(self.pause_s * 2 ** (failed - 1), self.pause_max_s)


# The take-off's GUIDED step: a required step, tried again a second after it failed, five times.
TAKEOFF_RETRY = ModeRetry(attempts=5, pause_s=1.0, pause_max_s=1.0)
# AUTO after an upload or for an idle vehicle: three tries, the pauses doubling from 0.5 s.
MISSION_RETRY = ModeRetry(attempts=3, pause_s=0.5)
# The operator's LOITER and AUTO: one try (a hold is kept by ``keep_held``; a resume's AUTO
# that failed by the station's idle rescue).
ONCE = ModeRetry(attempts=1)


class ModeCommand:
    """One DO_SET_MODE to one vehicle, tried ``retry.attempts`` times (each with its resends)."""

    def __init__(self, sysid: int, comp: int, mode: int, params: list[float], own: tuple[int, int],
                 timeouts: Callable[[], Any], retry: ModeRetry, seen_ends: bool = False) -> None:
        self.sysid, self.comp, self.mode = sysid, comp, mode
        self.params, self.own, self.timeouts, self.retry = params, own, timeouts, retry
        self.seen_ends = seen_ends  # the heartbeat showing the mode ends it too
        self.attempts = 0
        self.running: OneCommand | None = None
        self.retry_at: float | None = None
        self.done = False
        self._events: list[ModeSet | ModeNotSet] = []

    def start(self, now: float) -> list[Any]:
        self.attempts += 1
        self.running = OneCommand(self.sysid, self.comp, M.MAV_CMD_DO_SET_MODE, self.params, *self.own,
                                  timeouts=self.timeouts())
        return self.running.start(now) + self._collect(now)

    def handle_message(self, msg: Any, now: float) -> list[Any]:
        if self.done:
            return []
        if self.seen_ends and msg.get_type() == "HEARTBEAT" and int(msg.custom_mode) == self.mode:
            self._finish(ModeSet(self.sysid, self.mode, seen=True))
            return []
        if self.running is None:
            return []
        return self.running.handle_message(msg, now) + self._collect(now)

    def handle_timer(self, now: float) -> list[Any]:
        if self.done:
            return []
        if self.running is not None:
            return self.running.handle_timer(now) + self._collect(now)
        if self.retry_at is not None and now >= self.retry_at:
            self.retry_at = None
            return self.start(now)
        return []

    def next_timer(self) -> float | None:
        if self.done:
            return None
        return self.running.next_timer() if self.running is not None else self.retry_at

    def poll_events(self) -> list[ModeSet | ModeNotSet]:
        out, self._events = self._events, []
        return out

    def cancel(self) -> None:
        """Stop trying: no more sends, no event."""
        self.done, self.running, self.retry_at = True, None, None

    def _collect(self, now: float) -> list[Any]:
        for ev in self.running.poll_events() if self.running is not None else []:
            self.running = None
            if isinstance(ev, CommandAccepted):
                self._finish(ModeSet(self.sysid, self.mode, ev.retries, ev.elapsed_s))
            elif isinstance(ev, CommandFailed) and self.attempts >= self.retry.attempts:
                self._finish(ModeNotSet(self.sysid, self.mode, ev.reason, ev.result, self.attempts))
            else:
                self.retry_at = now + self.retry.pause(self.attempts)
        return []

    def _finish(self, ev: ModeSet | ModeNotSet) -> None:
        self.done, self.running, self.retry_at = True, None, None
        self._events.append(ev)


class ModeKeeper:
    """Every vehicle's mode commands and the swarm's hold flag."""

    def __init__(self, autopilot: Autopilot = ARDUCOPTER, own_system: int = 255, own_component: int = 190,
                 link_quality: LinkQuality | None = None,
                 kind_of: Callable[[int], int | None] | None = None) -> None:
        self.autopilot = autopilot  # for a vehicle whose autopilot is not known (``kind_of`` None)
        self.kind_of = kind_of  # sysid -> its HEARTBEAT.autopilot (MAV_AUTOPILOT_*), None: not heard
        self.own = (own_system, own_component)
        self.link_quality = link_quality or (lambda sysid: (0.1, 0.0))
        self.held = False
        self.commands: dict[int, ModeCommand] = {}  # the keeper's own (operator), one per vehicle
        self.last_mode_at: dict[int, float] = {}  # sysid -> wall s of its last own mode command
        self.asked: dict[int, int] = {}  # sysid -> the custom mode last asked of it (any mode command made here)
        self.failures: deque[str] = deque(maxlen=50)  # newest last
        self._reasserts: dict[int, int] = {}  # sysid -> reasserts since it was last seen in LOITER
        # how the keeper's own mode commands ended: ACK accepted, mode seen in the heartbeat first, failed
        self.counters = {"mode_acked": 0, "mode_seen": 0, "mode_failed": 0, "mode_reasserted": 0}
        self._events: list[ModeSet | ModeNotSet] = []

    def is_held(self) -> bool:
        return self.held

    def autopilot_of(self, sysid: int) -> Autopilot:
        """The personality vehicle ``sysid`` is told its modes in (its HEARTBEAT's autopilot)."""
        kind = self.kind_of(sysid) if self.kind_of is not None else None
        return for_heartbeat(kind) or self.autopilot

    def flown(self, sysid: int) -> bool:
        """Is ``sysid``'s autopilot one the GCS flies (ArduPilot, PX4)? True while unknown."""
        kind = self.kind_of(sysid) if self.kind_of is not None else None
        return kind is None or for_heartbeat(kind) is not None

    # ---- mode commands ----------------------------------------------------------------
    def command(self, sysid: int, comp: int, mode: int, retry: ModeRetry, seen_ends: bool = False) -> ModeCommand:
        """A mode command for a sequence that runs it as one of its steps (take-off, uploader)."""
        params = [*self.autopilot_of(sysid).set_mode_params(mode), 0.0, 0.0, 0.0, 0.0]
        self.asked[sysid] = mode
        return ModeCommand(sysid, comp, mode, params, self.own,
                           lambda: command_timeouts(*self.link_quality(sysid)), retry, seen_ends)

    def set_mode(self, sysid: int, comp: int, mode: int, now: float) -> Out:
        """Send ``mode`` to a vehicle, run by the keeper (the newest one per vehicle wins)."""
        cmd = self.commands[sysid] = self.command(sysid, comp, mode, ONCE, seen_ends=True)
        self.last_mode_at[sysid] = now
        return [(sysid, m) for m in cmd.start(now)] + self._settle(sysid, cmd)

    def pending(self, sysid: int) -> bool:
        """Is one of the keeper's own mode commands to ``sysid`` still running?"""
        return sysid in self.commands

    # ---- the hold ---------------------------------------------------------------------
    def hold(self) -> bool:
        """Hold the swarm; False when it was held already."""
        if self.held:
            return False
        self.held = True
        self._reasserts.clear()
        return True

    def release(self) -> bool:
        """Lift a hold (resume, retarget, abort); False when there was none. Mode commands
        still running end: a LOITER resent after the release would stop a vehicle again."""
        was, self.held = self.held, False
        for cmd in self.commands.values():
            cmd.cancel()
        self.commands.clear()
        return was

    def keep_held(self, now: float, flying: Iterable[tuple[int, int, int]]) -> Out:
        """Tell held vehicles seen out of LOITER (``flying``: sysid, comp, custom mode) LOITER
        again, less and less often while it does not take."""
        out: Out = []
        for sysid, comp, mode in flying if self.held else ():
            ap = self.autopilot_of(sysid)
            if ap.holds(mode):
                self._reasserts.pop(sysid, None)
                continue
            if sysid in self.commands:
                continue
            n = self._reasserts.get(sysid, 0)
            if now - self.last_mode_at.get(sysid, -math.inf) >= min(REASSERT_S * 2 ** n, REASSERT_MAX_S):
                self.counters["mode_reasserted"] += 1
                self._reasserts[sysid] = n + 1
                out += self.set_mode(sysid, comp, ap.loiter, now)
        return out

    # ---- the machine ------------------------------------------------------------------
    def handle_message(self, sysid: int, msg: Any, now: float) -> Out:
        cmd = self.commands.get(sysid)
        if cmd is None:
            return []
        return [(sysid, m) for m in cmd.handle_message(msg, now)] + self._settle(sysid, cmd)

    def handle_timer(self, now: float) -> Out:
        out: Out = []
        for sysid, sent in fire_due(self.commands, now):
            out += sent + self._settle(sysid, self.commands[sysid])
        return out

    def next_timer(self) -> float | None:
        return earliest(self.commands.values())

    def poll_events(self) -> list[ModeSet | ModeNotSet]:
        out, self._events = self._events, []
        return out

    def alerts(self) -> list[str]:
        """Mode commands that failed, for the status key (the service shows each text once)."""
        return list(self.failures)

    def _settle(self, sysid: int, cmd: ModeCommand) -> Out:
        for ev in cmd.poll_events():
            if isinstance(ev, ModeSet):
                self.counters["mode_seen" if ev.seen else "mode_acked"] += 1
            else:
                self.counters["mode_failed"] += 1
                name = self.autopilot_of(sysid).mode_name(ev.mode)
                self.failures.append(f"sysid {sysid}: mode {name} not set: {result_name(ev.result)}")
            self._events.append(ev)
            if self.commands.get(sysid) is cmd:
                del self.commands[sysid]
        return []
