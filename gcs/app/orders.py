"""Operator commands applied to the running service: set target, hold, resume, abort.

``Operations`` is the service's side of ``gcs.edge.operator_channel.OperatorChannel`` (the
authenticated queryable on ``antijam/<swarm>/command``). It runs on the service's I/O
thread only: ``poll(now)`` (each ``Service.step``) lets the channel run its queued
commands through ``apply`` and returns the MAVLink messages to send, ``[(sysid, msg)]``;
``handle_message(sysid, msg, now)`` takes each message a vehicle sends (its
COMMAND_ACKs). What each command does, as an ArduCopter ground station would:

- ``set-target X Y``: the formation target moves (``Controller.retarget``); the next
  tick gives every vehicle not lost a slot there and a new mission (safety checks and
  avoidance as usual; reason ``"operator"``), sent urgently: a reposition first, so it
  turns at once, then the upload, then AUTO. Lifts a hold. Refused when the target or
  one of its slots lies outside the geofence.
- ``hold``: LOITER (custom mode 5) for every vehicle in the air, by MAV_CMD_DO_SET_MODE
  with ACK and retries (``gcs.fleet.takeoff.OneCommand``, ``command_timeouts``); the controller
  sends no new missions while held. A vehicle seen in another mode while held (an upload
  begun before the hold ended with AUTO) is told LOITER again.
- ``resume``: AUTO (mode 3) on the missions they have; the next tick re-plans the
  vehicles whose paths the zones now threaten.
- ``abort``: every vehicle to its slot at home (local (0, 0)), through the same
  avoidance, reason ``"abort"``; lifts a hold.

While held, nothing else the service does moves a vehicle: no new missions, no
repositions, no AUTO (``Uploader.hold``; an upload already running lands and is only made
current; the service's own "idle in GUIDED -> AUTO" rescue waits for the resume).

A mode change counts as done on its COMMAND_ACK or as soon as the vehicle's heartbeat
shows the mode (so it also works where the ACKs are not handed to ``handle_message``).
One that fails (DENIED, timeout) is an alert on ``antijam/<swarm>/status`` (``alerts``)
and is not the end of it: a held vehicle out of LOITER is told again (backing off from
``REASSERT_S`` to ``REASSERT_MAX_S``), and after a resume the service tells a vehicle
left in LOITER or GUIDED on its mission, not arrived, AUTO again. The reply names what was
done, or why not ("resume: not held").

Mode numbers are ArduCopter's (custom modes 3 AUTO, 5 LOITER): a PX4 vehicle (its
custom_mode packs main/sub modes differently) would be sent the wrong mode; ArduCopter
only, like the rest of the service's mode handling (``gcs.fleet.takeover``, ``gcs.fleet.uploader``).
"""
from __future__ import annotations

import math
import os
from collections import deque
from dataclasses import dataclass
from typing import Any

from gcs.control.slots import formation_goals
from gcs.fleet.takeoff import COPTER_AUTO, COPTER_LOITER, OneCommand, command_timeouts, set_mode_params
from gcs.edge.keys import SigningKeyError, load_swarm_key
from gcs.edge.operator_channel import OperatorChannel, OperatorCommand
from gcs.protocol.command import CommandAccepted, CommandFailed, result_name
from gcs.protocol.mission_types import DIALECT as M
from gcs.control.safety import Geofence

# ArduCopter custom modes (ArduCopter/mode.h).
# A held vehicle seen out of LOITER this long after its last mode command is told again (s, wall).
REASSERT_S = 1.0
REASSERT_MAX_S = 8.0  # ... doubling per reassert that did not take, up to this
MODE_NAMES = {COPTER_AUTO: "AUTO", COPTER_LOITER: "LOITER"}
HOME_XY = (0.0, 0.0)  # the local frame's origin is the plan home (DESIGN "Scenario file")

Out = list[tuple[int, Any]]


@dataclass
class ModeChange:
    """One DO_SET_MODE in flight to one vehicle."""

    mode: int
    command: OneCommand
    started: float  # wall s


class Operations:
    """Operator commands for one ``gcs.app.service.Service``; every method runs on its I/O thread."""

    def __init__(self, svc: Any) -> None:
        self.svc = svc
        self.channel: OperatorChannel | None = None
        self.held = False
        self.modes: dict[int, ModeChange] = {}  # sysid -> mode command in flight
        self.last_mode_at: dict[int, float] = {}  # sysid -> wall s of its last mode command
        self.mode_failures: deque[str] = deque(maxlen=50)  # newest last
        self._reasserts: dict[int, int] = {}  # sysid -> reasserts since it was last seen in LOITER
        # how mode commands ended: ACK accepted, mode seen in the heartbeat first, failed
        self.counters = {"mode_acked": 0, "mode_seen": 0, "mode_failed": 0, "mode_reasserted": 0}
        self.applied: deque[tuple[str, bool, str]] = deque(maxlen=200)  # (command, accepted, reason), newest last
        self._out: Out = []
        self._now = 0.0

    # ---- the service's entry points -------------------------------------------------
    def poll(self, now: float) -> Out:
        """Apply queued operator commands, run mode-command timers, keep a hold; what to send."""
        self._now = now
        if self.svc.controller.held and not self.held:  # a hold restored by a restarted GCS (gcs.fleet.takeover)
            self.held = True
            self._out += self.svc.uploader.hold(True, now)
        if self.channel is not None:
            self.channel.poll()
        for sysid, mc in list(self.modes.items()):
            due = mc.command.next_timer()
            if due is not None and now >= due:
                self._out += [(sysid, m) for m in mc.command.handle_timer(now)]
            self._settle(sysid, mc)
        if self.held:
            self._keep_held(now)
        out, self._out = self._out, []
        return out

    def handle_message(self, sysid: int, msg: Any, now: float) -> Out:
        """A message heard from ``sysid`` (its COMMAND_ACK ends a mode command)."""
        mc = self.modes.get(sysid)
        if mc is None:
            return []
        out = [(sysid, m) for m in mc.command.handle_message(msg, now)]
        self._settle(sysid, mc)
        return out

    def next_timer(self) -> float | None:
        """Wall time of the earliest mode-command resend, or None."""
        return min((t for mc in self.modes.values() if (t := mc.command.next_timer()) is not None), default=None)

    def alerts(self) -> list[str]:
        """Mode commands that failed, for the status key (the service shows each text once)."""
        return list(self.mode_failures)

    def close(self) -> None:
        if self.channel is not None:
            self.channel.close()

    # ---- the commands ------------------------------------------------------------------
    def apply(self, cmd: OperatorCommand) -> tuple[bool, str]:
        """Apply one authenticated command; ``(accepted, reason)`` for its reply."""
        handler = {"set-target": self._set_target, "hold": self._hold, "resume": self._resume,
                   "abort": self._abort}.get(cmd.command)
        accepted, reason = handler(cmd) if handler is not None else (False, f"unknown command {cmd.command!r}")
        self.applied.append((cmd.command, accepted, reason))
        return accepted, f"{cmd.command}: {reason}"

    def _set_target(self, cmd: OperatorCommand) -> tuple[bool, str]:
        if cmd.target is None or not all(math.isfinite(c) for c in cmd.target):
            return False, "needs a finite target x, y (m)"
        problem = self._outside_fence(cmd.target)
        if problem:
            return False, problem
        return self._go(cmd.target, "operator", f"formation target now ({cmd.target[0]:.1f}, {cmd.target[1]:.1f})")

    def _abort(self, cmd: OperatorCommand) -> tuple[bool, str]:
        return self._go(HOME_XY, "abort", f"returning home ({HOME_XY[0]:.1f}, {HOME_XY[1]:.1f})")

    def _go(self, target: tuple[float, float], reason: str, what: str) -> tuple[bool, str]:
        svc = self.svc
        if svc.started and not any(not v.lost and v.conflict is None for v in svc.swarm.vehicles.values()):
            return False, "every vehicle is lost: nothing to send (the old target stays)"
        was_held = self.held
        self.held = False
        self.modes.clear()  # a LOITER resent after the reposition would stop it again
        self.svc.uploader.hold(False, self._now)
        self.svc.controller.retarget(target, reason)
        n = len(self._flying())
        if not self.svc.started:
            return True, f"{what}; the first plan goes there"
        return True, f"{what}; new missions for {n} vehicle(s) follow" + ("; hold lifted" if was_held else "")

    def _hold(self, cmd: OperatorCommand) -> tuple[bool, str]:
        if self.held:
            return False, "already held"
        if not self.svc.started:
            return False, "the swarm has no mission yet"
        flying = self._flying()
        if not flying:
            return False, "no vehicle in the air"
        self.held = True
        self.svc.controller.hold()
        self._out += self.svc.uploader.hold(True, self._now)  # no AUTO, reposition or start may follow
        self._reasserts.clear()
        for sysid in flying:
            self._set_mode(sysid, COPTER_LOITER)
        return True, f"LOITER sent to {len(flying)} vehicle(s) {flying}; no new missions until resume"

    def _resume(self, cmd: OperatorCommand) -> tuple[bool, str]:
        if not self.held:
            return False, "not held"
        self.held = False
        self.modes.clear()
        self.svc.controller.resume()
        up = self.svc.uploader
        up.hold(False, self._now)
        # not the arrived: AUTO on a finished mission restarts it from waypoint 1 (ArduPilot)
        ready = [s for s in self._flying() if up.active_version(s) > 0 and s not in self.svc.reached]
        for sysid in ready:
            self._set_mode(sysid, COPTER_AUTO)
        return True, f"AUTO sent to {len(ready)} vehicle(s) {ready}; paths the zones threaten now are re-planned"

    # ---- helpers -------------------------------------------------------------------------
    def _flying(self) -> list[int]:
        """Sysids of vehicles in the air and not lost."""
        svc = self.svc
        return [s for s, v in sorted(svc.swarm.vehicles.items())
                if not v.lost and v.conflict is None and v.fix is not None and svc.flight.ready(s)]

    def _outside_fence(self, target: tuple[float, float]) -> str:
        """Why ``target`` may not be flown to (the point or one of its slots outside the fence), or ''."""
        fence = Geofence.coerce(self.svc.cfg.geofence)
        if fence is None:
            return ""
        if not fence.contains(target):
            return f"({target[0]:.1f}, {target[1]:.1f}) is outside the geofence"
        vs = [v for s, v in sorted(self.svc.swarm.vehicles.items()) if not v.lost and v.fix is not None]
        cfg = self.svc.cfg
        for v, slot in zip(vs, formation_goals([(v.fix.x, v.fix.y) for v in vs], target, cfg.formation, cfg.spacing_m)):
            if not fence.contains(slot):
                return f"the slot of sysid {v.sysid} ({slot[0]:.1f}, {slot[1]:.1f}) is outside the geofence"
        return ""

    def _set_mode(self, sysid: int, mode: int) -> None:
        v = self.svc.swarm.vehicles.get(sysid)
        if v is None:
            return
        cfg = self.svc.cfg
        cmd = OneCommand(sysid, v.comp_id, M.MAV_CMD_DO_SET_MODE,
                         list(set_mode_params(mode)),
                         cfg.source_system, timeouts=command_timeouts(*self.svc.uploader.link_quality(sysid)))
        self.modes[sysid] = ModeChange(mode, cmd, self._now)
        self.last_mode_at[sysid] = self._now
        self._out += [(sysid, m) for m in cmd.start(self._now)]

    def _settle(self, sysid: int, mc: ModeChange) -> None:
        """End a mode command on its final ACK, or once the heartbeat shows the mode."""
        v = self.svc.swarm.vehicles.get(sysid)
        events = mc.command.poll_events()
        if any(isinstance(e, CommandAccepted) for e in events):
            self.counters["mode_acked"] += 1
        elif v is not None and v.custom_mode == mc.mode:
            self.counters["mode_seen"] += 1
        elif failed := [e for e in events if isinstance(e, CommandFailed)]:
            self.counters["mode_failed"] += 1
            name = MODE_NAMES.get(mc.mode, str(mc.mode))
            self.mode_failures.append(f"sysid {sysid}: mode {name} not set: {result_name(failed[0].result)}")
        else:
            return
        if self.modes.get(sysid) is mc:
            del self.modes[sysid]

    def _keep_held(self, now: float) -> None:
        for sysid in self._flying():
            v = self.svc.swarm.vehicles[sysid]
            if v.custom_mode == COPTER_LOITER:
                self._reasserts.pop(sysid, None)
                continue
            if sysid in self.modes:
                continue
            n = self._reasserts.get(sysid, 0)
            if now - self.last_mode_at.get(sysid, -math.inf) >= min(REASSERT_S * 2 ** n, REASSERT_MAX_S):
                self.counters["mode_reasserted"] += 1
                self._reasserts[sysid] = n + 1
                self._set_mode(sysid, COPTER_LOITER)


def attach_operator(svc: Any, session: Any) -> Operations | None:
    """``Operations`` serving ``antijam/<swarm>/command`` on ``session``, or None when the
    config's ``operator.enabled`` is false. The key is the swarm key (the MAVLink signing
    key: ``signing_key_file``, else the environment); without one every command is refused."""
    cfg = svc.cfg
    op = cfg.operator
    if not op.enabled:
        return None
    try:
        key = load_swarm_key(cfg.signing_key_file, os.environ)
    except SigningKeyError:
        key = None  # parse_config already refused a bad key; never here in practice
    ops = Operations(svc)
    ops.channel = OperatorChannel(session, cfg.swarm, key, ops.apply, op.log_file)
    svc.log(f"operator commands on {ops.channel.key_expr}" + ("" if key else " (no swarm key: every one is refused)"))
    return ops
