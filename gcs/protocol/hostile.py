"""Hostile input at the GCS's links: what is refused, and the counters that say so.

Pure: no sockets, no clock. ``absurd`` looks at one decoded, CRC-valid frame and says
why its values cannot be believed (a position off the globe or not finite, a sender
that is no vehicle, a mission count no autopilot holds); ``HostileCounters`` counts
every refusal by kind, so the status report can show what a link is being fed.

The kinds (each a counter): ``malformed`` (no frame where one should start),
``truncated`` (a frame that runs past its datagram), ``bad_crc``, ``unknown_msgid``
(pymavlink passes those unchecked), ``bad_source`` (system id 0 is the broadcast
address, never a sender), ``fake_vehicle`` (a vehicle heartbeat from system 255, the
ground stations' id), ``absurd_values``, and the signing refusals ``unsigned``,
``bad_signature``, ``replayed``.
"""
from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass, fields
from typing import Any

# MAV_TYPE_GCS: the only thing system 255 may say it is.
MAV_TYPE_GCS = 6
# Larger than any autopilot's mission store (ArduPilot on an SD card: a few thousand;
# 65535 is what a hostile count looks like). Items.
MAX_MISSION_ITEMS = 10_000
# |altitude| above this is not a vehicle's (mm, MAVLink's unit): 100 km.
MAX_ALT_MM = 100_000_000
LAT_E7_MAX, LON_E7_MAX = 900_000_000, 1_800_000_000


@dataclass
class HostileCounters:
    """Frames (or datagrams, for ``malformed``/``truncated``) refused, by kind."""

    malformed: int = 0
    truncated: int = 0
    bad_crc: int = 0
    unknown_msgid: int = 0
    bad_source: int = 0
    fake_vehicle: int = 0
    absurd_values: int = 0
    unsigned: int = 0
    bad_signature: int = 0
    replayed: int = 0

    def count(self, reason: str) -> None:
        """Add one refusal of kind ``reason`` (a field name; unknown kinds count as malformed)."""
        name = reason if reason in _NAMES else "malformed"
        setattr(self, name, getattr(self, name) + 1)

    def total(self) -> int:
        return sum(self.as_dict().values())

    def as_dict(self) -> dict[str, int]:
        return {f: getattr(self, f) for f in _NAMES}


_NAMES = tuple(f.name for f in fields(HostileCounters))


def _finite(*values: float) -> bool:
    return all(math.isfinite(v) for v in values)


def _global_position_int(m: Any) -> bool:
    return abs(m.lat) <= LAT_E7_MAX and abs(m.lon) <= LON_E7_MAX and abs(m.relative_alt) <= MAX_ALT_MM \
        and abs(m.alt) <= MAX_ALT_MM


def _mission_item_int(m: Any) -> bool:
    return _finite(m.z, m.param1, m.param2, m.param3, m.param4) and abs(m.x) <= LAT_E7_MAX and abs(m.y) <= LON_E7_MAX


def _mission_item(m: Any) -> bool:
    return _finite(m.x, m.y, m.z) and abs(m.x) <= 90.0 and abs(m.y) <= 180.0


def _local_position_ned(m: Any) -> bool:
    return _finite(m.x, m.y, m.z, m.vx, m.vy, m.vz)


# Message type -> a check of its values (True: believable). Types the GCS acts on.
VALUE_CHECKS: dict[str, Callable[[Any], bool]] = {
    "GLOBAL_POSITION_INT": _global_position_int,
    "MISSION_ITEM_INT": _mission_item_int,
    "MISSION_ITEM": _mission_item,
    "MISSION_COUNT": lambda m: 0 <= m.count <= MAX_MISSION_ITEMS,
    "NAMED_VALUE_FLOAT": lambda m: _finite(m.value),
    "LOCAL_POSITION_NED": _local_position_ned,
    "GPS_RAW_INT": lambda m: abs(m.lat) <= LAT_E7_MAX and abs(m.lon) <= LON_E7_MAX,
}


def absurd(msg: Any) -> str | None:
    """Why a decoded frame is refused ("bad_source", "fake_vehicle", "absurd_values"), or None."""
    sysid = msg.get_srcSystem()
    kind = msg.get_type()
    if sysid == 0:
        return "bad_source"
    if sysid == 255 and kind == "HEARTBEAT" and msg.type != MAV_TYPE_GCS:
        return "fake_vehicle"
    check = VALUE_CHECKS.get(kind)
    if check is not None and not check(msg):
        return "absurd_values"
    return None
