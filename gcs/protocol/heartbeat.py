"""Heartbeat supervision: which vehicles are heard, and which went silent.

Rules for this module: ``HeartbeatSupervisor`` is sans-IO. ``handle_message`` and
``handle_timer`` take ``now`` (s, the caller's wall clock) and return messages to send
(always none: it only listens, but it has the same shape as the other machines); the
caller calls ``handle_timer`` at ``next_timer()`` and drains events with
``poll_events()``. A jammed link that goes silent is an event (``VehicleLost``), not an
exception, as wsproto treats a lost transport.
"""
from __future__ import annotations

from dataclasses import dataclass
from typing import Any

from gcs.protocol.mission_types import DIALECT, src_of

# mavlink.io heartbeat service: heartbeats come at 1 Hz and a system counts as gone
# after several are missed; we default to three missed beats plus slack.
DEFAULT_TIMEOUT_S = 3.5
MAV_TYPE_GCS = DIALECT.MAV_TYPE_GCS


@dataclass(frozen=True)
class VehicleFound:
    """A vehicle was heard for the first time, or again after it was lost."""

    sysid: int
    at: float


@dataclass(frozen=True)
class VehicleLost:
    """A vehicle sent no heartbeat for the timeout; ``silent_s`` is how long (s)."""

    sysid: int
    silent_s: float


HeartbeatEvent = VehicleFound | VehicleLost


@dataclass
class _Vehicle:
    last_heard: float
    alive: bool = True
    heartbeat: Any = None


class HeartbeatSupervisor:
    """Tracks every system id that sends heartbeats (ground stations excluded).

    ``timeout_s``: silence (s) after which a vehicle is lost. ``any_message``: count
    any message from the vehicle as a sign of life, not only HEARTBEAT. ``own_system``:
    our own sysid, never tracked.
    """

    def __init__(self, timeout_s: float = DEFAULT_TIMEOUT_S, any_message: bool = False,
                 own_system: int | None = None) -> None:
        self.timeout_s = timeout_s
        self.any_message = any_message
        self.own_system = own_system
        self._vehicles: dict[int, _Vehicle] = {}
        self._events: list[HeartbeatEvent] = []

    def handle_message(self, msg: Any, now: float) -> list[Any]:
        """Note a sign of life from the message's sender; returns []."""
        kind = msg.get_type()
        if kind != "HEARTBEAT" and not self.any_message:
            return []
        sysid, _ = src_of(msg)
        if sysid == self.own_system or sysid == 0:
            return []
        if kind == "HEARTBEAT" and getattr(msg, "type", None) == MAV_TYPE_GCS:
            return []
        v = self._vehicles.get(sysid)
        if kind != "HEARTBEAT" and v is None:
            return []  # only a heartbeat introduces a new vehicle
        if v is None:
            v = self._vehicles[sysid] = _Vehicle(last_heard=now)
            self._events.append(VehicleFound(sysid, now))
        elif not v.alive:
            v.alive = True
            self._events.append(VehicleFound(sysid, now))
        v.last_heard = max(v.last_heard, now)
        if kind == "HEARTBEAT":
            v.heartbeat = msg
        return []

    def next_timer(self) -> float | None:
        """When the next live vehicle would be lost, or None."""
        due = [v.last_heard + self.timeout_s for v in self._vehicles.values() if v.alive]
        return min(due, default=None)

    def handle_timer(self, now: float) -> list[Any]:
        """Mark vehicles silent for the timeout as lost; returns []."""
        for sysid, v in sorted(self._vehicles.items()):
            if v.alive and now >= v.last_heard + self.timeout_s:
                v.alive = False
                self._events.append(VehicleLost(sysid, now - v.last_heard))
        return []

    def poll_events(self) -> list[HeartbeatEvent]:
        """The events since the last call, oldest first."""
        events, self._events = self._events, []
        return events

    # --- queries

    def alive(self, sysid: int) -> bool:
        """Whether ``sysid`` is currently heard."""
        v = self._vehicles.get(sysid)
        return v is not None and v.alive

    def last_heard(self, sysid: int) -> float | None:
        """When ``sysid`` last gave a sign of life (s, caller's clock), or None."""
        v = self._vehicles.get(sysid)
        return v.last_heard if v is not None else None

    def last_heartbeat(self, sysid: int) -> Any:
        """The last HEARTBEAT message from ``sysid`` (mode, armed state), or None."""
        v = self._vehicles.get(sysid)
        return v.heartbeat if v is not None else None

    @property
    def sysids(self) -> list[int]:
        """Every system id ever heard, sorted."""
        return sorted(self._vehicles)
