"""Operator commands applied to the running service: set target, hold, resume, abort.

``Operations`` is the service's side of ``gcs.edge.operator_channel.OperatorChannel`` (the
authenticated queryable on ``antijam/<swarm>/command``). It runs on the service's I/O
thread only, between control ticks: ``poll(now)`` lets the channel run its queued
commands through ``apply`` and returns the MAVLink messages to send, ``[(sysid, msg)]``.
It is given what it acts on (``Collaborators``): the station's vehicles, the mode keeper
(which owns the hold flag and runs the mode commands, their ACKs included), the uploader
and the controller's orders; never the service. What each command does, as an
ArduCopter ground station would:

- ``set-target X Y``: the formation target moves (``Controller.retarget``); the next
  tick gives every vehicle not lost a slot there and a new mission (safety checks and
  avoidance as usual; reason ``"operator"``), sent urgently: a reposition first, so it
  turns at once, then the upload, then AUTO. Lifts a hold. Refused when the target or
  one of its slots lies outside the geofence.
- ``hold``: LOITER for every vehicle in the air, by MAV_CMD_DO_SET_MODE with ACK and
  retries (``gcs.fleet.modes.ModeKeeper.set_mode``); the controller
  sends no new missions while held. A vehicle seen in another mode while held (an upload
  begun before the hold ended with AUTO) is told LOITER again.
- ``resume``: AUTO on the missions they have; the next tick re-plans the
  vehicles whose paths the zones now threaten.
- ``abort``: every vehicle to its slot at home (local (0, 0)), through the same
  avoidance, reason ``"abort"``; lifts a hold.

While held, nothing else the service does moves a vehicle: no new missions, no
repositions, no AUTO (``Uploader.on_hold``; an upload already running lands and is only made
current; the station's own "idle in GUIDED -> AUTO" rescue waits for the resume).

A mode change counts as done on its COMMAND_ACK or as soon as the vehicle's heartbeat
shows the mode (so it also works where the ACKs are not handed to ``handle_message``).
One that fails (DENIED, timeout) is an alert on ``antijam/<swarm>/status`` (``alerts``)
and is not the end of it: a held vehicle out of LOITER is told again (backing off from
``REASSERT_S`` to ``REASSERT_MAX_S``, ``ModeKeeper.keep_held``), and after a resume the station tells a vehicle
left in LOITER or GUIDED on its mission, not arrived, AUTO again. The reply names what was
done, or why not ("resume: not held").

Mode numbers are each vehicle's autopilot personality's (``ModeKeeper.autopilot_of``:
ArduCopter LOITER/AUTO, PX4 AUTO.LOITER/AUTO.MISSION).
"""
from __future__ import annotations

import math
import os
from collections import deque
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any, Protocol

from gcs.control.slots import formation_goals
from gcs.control.safety import Geofence
from gcs.edge.keys import SigningKeyError, load_operator_root
from gcs.edge.operator_channel import OperatorChannel, OperatorCommand
from gcs.fleet.modes import ModeKeeper
from gcs.fleet.swarm import Swarm
from gcs.fleet.uploader import Uploader

HOME_XY = (0.0, 0.0)  # the local frame's origin is the plan home (DESIGN "Scenario file")

Out = list[tuple[int, Any]]


class Orders(Protocol):
    """The controller's order interface: handed to it between ticks (``gcs.app.service``)."""

    @property
    def target(self) -> tuple[float, float]: ...

    def retarget(self, target: tuple[float, float], reason: str = "operator") -> None: ...


@dataclass(frozen=True)
class Collaborators:
    """What ``Operations`` acts on, each passed in (no service): see the module docstring."""

    swarm: Swarm
    modes: ModeKeeper
    uploader: Uploader
    orders: Orders
    flying: Callable[[], list[int]]  # sysids in the air and not lost
    started: Callable[[], bool]  # the first plan went out
    reached: Callable[[], frozenset[int]]  # arrived at their slots (as of the last tick)
    geofence: Any = None
    formation: str = "triangle"
    spacing_m: float = 10.0


class Operations:
    """Operator commands; every method runs on the service's I/O thread, between ticks."""

    def __init__(self, parts: Collaborators) -> None:
        self.parts = parts
        self.channel: OperatorChannel | None = None
        self.applied: deque[tuple[str, bool, str]] = deque(maxlen=200)  # (command, accepted, reason), newest last
        self._out: Out = []
        self._now = 0.0

    @property
    def held(self) -> bool:
        return self.parts.modes.held

    # ---- the service's entry points -------------------------------------------------
    def poll(self, now: float) -> Out:
        """Apply queued operator commands; what to send."""
        self._now = now
        if self.channel is not None:
            self.channel.poll()
        out, self._out = self._out, []
        return out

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
        p = self.parts
        if p.started() and not any(not v.lost and v.conflict is None for v in p.swarm.vehicles.values()):
            return False, "every vehicle is lost: nothing to send (the old target stays)"
        was_held = p.modes.release()  # a LOITER resent after the reposition would stop it again
        p.orders.retarget(target, reason)
        n = len(p.flying())
        if not p.started():
            return True, f"{what}; the first plan goes there"
        return True, f"{what}; new missions for {n} vehicle(s) follow" + ("; hold lifted" if was_held else "")

    def _hold(self, cmd: OperatorCommand) -> tuple[bool, str]:
        p = self.parts
        if p.modes.held:
            return False, "already held"
        if not p.started():
            return False, "the swarm has no mission yet"
        flying = p.flying()
        if not flying:
            return False, "no vehicle in the air"
        p.modes.hold()
        self._out += p.uploader.on_hold(self._now)  # no AUTO, reposition or start may follow
        for sysid in flying:
            self._set_mode(sysid, p.modes.autopilot_of(sysid).loiter)
        return True, f"LOITER sent to {len(flying)} vehicle(s) {flying}; no new missions until resume"

    def _resume(self, cmd: OperatorCommand) -> tuple[bool, str]:
        p = self.parts
        if not p.modes.release():
            return False, "not held"
        # not the arrived: AUTO on a finished mission restarts it from waypoint 1 (ArduPilot)
        reached = p.reached()
        ready = [s for s in p.flying() if p.uploader.active_version(s) > 0 and s not in reached]
        for sysid in ready:
            self._set_mode(sysid, p.modes.autopilot_of(sysid).auto)
        return True, f"AUTO sent to {len(ready)} vehicle(s) {ready}; paths the zones threaten now are re-planned"

    # ---- helpers -------------------------------------------------------------------------
    def _outside_fence(self, target: tuple[float, float]) -> str:
        """Why ``target`` may not be flown to (the point or one of its slots outside the fence), or ''."""
        p = self.parts
        fence = Geofence.coerce(p.geofence)
        if fence is None:
            return ""
        if not fence.contains(target):
            return f"({target[0]:.1f}, {target[1]:.1f}) is outside the geofence"
        vs = [v for s, v in sorted(p.swarm.vehicles.items()) if not v.lost and v.fix is not None]
        for v, slot in zip(vs, formation_goals([(v.fix.x, v.fix.y) for v in vs], target, p.formation, p.spacing_m)):
            if not fence.contains(slot):
                return f"the slot of sysid {v.sysid} ({slot[0]:.1f}, {slot[1]:.1f}) is outside the geofence"
        return ""

    def _set_mode(self, sysid: int, mode: int) -> None:
        v = self.parts.swarm.vehicles.get(sysid)
        if v is not None:
            self._out += self.parts.modes.set_mode(sysid, v.comp_id, mode, self._now)


def attach_operator(ops: Operations, session: Any, cfg: Any, log: Callable[[str], None]) -> Operations | None:
    """``ops`` serving ``antijam/<swarm>/command`` on ``session``, or None when the config's
    ``operator.enabled`` is false. The key is the swarm key (the MAVLink signing key:
    ``signing_key_file``, else the environment); without one every command is refused."""
    op = cfg.operator
    if not op.enabled:
        return None
    try:
        key = load_operator_root(cfg.signing_key_file, os.environ)
    except SigningKeyError:
        key = None  # parse_config already refused a bad key; never here in practice
    ops.channel = OperatorChannel(session, cfg.swarm, key, ops.apply, op.log_file)
    log(f"operator commands on {ops.channel.key_expr}" + ("" if key else " (no swarm key: every one is refused)"))
    return ops
