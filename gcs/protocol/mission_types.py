"""Mission items, the QGC WPL 110 text format, and what both mission sides share.

Rules for this module: plain values and pure functions. Messages are pymavlink message
objects of ``DIALECT``; nothing here reads a clock or touches a socket. Incoming
messages are recognised by ``get_type()`` name, never by class, so a message decoded
with another pymavlink dialect (``common`` or ``ardupilotmega``) is handled alike.
"""
from __future__ import annotations

import math
from dataclasses import dataclass, replace
from typing import Any

from pymavlink.dialects.v20 import ardupilotmega as DIALECT

# ardupilotmega includes common and also decodes what MAVProxy/ArduPilot GCSs send.
mavlink2 = DIALECT

MAV_MISSION_TYPE_MISSION = DIALECT.MAV_MISSION_TYPE_MISSION
MAV_MISSION_TYPE_FENCE = DIALECT.MAV_MISSION_TYPE_FENCE
MAV_MISSION_TYPE_RALLY = DIALECT.MAV_MISSION_TYPE_RALLY
MAV_MISSION_TYPE_ALL = DIALECT.MAV_MISSION_TYPE_ALL

MAV_MISSION_ACCEPTED = DIALECT.MAV_MISSION_ACCEPTED
MAV_MISSION_ERROR = DIALECT.MAV_MISSION_ERROR
MAV_MISSION_UNSUPPORTED_FRAME = DIALECT.MAV_MISSION_UNSUPPORTED_FRAME
MAV_MISSION_UNSUPPORTED = DIALECT.MAV_MISSION_UNSUPPORTED
MAV_MISSION_INVALID = DIALECT.MAV_MISSION_INVALID
MAV_MISSION_INVALID_SEQUENCE = DIALECT.MAV_MISSION_INVALID_SEQUENCE
MAV_MISSION_DENIED = DIALECT.MAV_MISSION_DENIED
MAV_MISSION_OPERATION_CANCELLED = DIALECT.MAV_MISSION_OPERATION_CANCELLED

MAV_COMP_ID_ALL = 0

# Frames whose x/y are latitude/longitude (MISSION_ITEM_INT carries them as deg * 1e7).
GLOBAL_FRAMES = frozenset(
    {
        DIALECT.MAV_FRAME_GLOBAL,
        DIALECT.MAV_FRAME_GLOBAL_RELATIVE_ALT,
        DIALECT.MAV_FRAME_GLOBAL_INT,
        DIALECT.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT,
        DIALECT.MAV_FRAME_GLOBAL_TERRAIN_ALT,
        DIALECT.MAV_FRAME_GLOBAL_TERRAIN_ALT_INT,
    }
)
# Frames where MISSION_ITEM_INT's x/y are plain integer parameters (no scaling).
UNSCALED_FRAMES = frozenset({DIALECT.MAV_FRAME_MISSION})
# MISSION_ITEM_INT scaling (common.xml): global deg * 1e7, local metres * 1e4.
GLOBAL_SCALE = 1e7
LOCAL_SCALE = 1e4
KNOWN_FRAMES = frozenset(DIALECT.enums["MAV_FRAME"].keys()) - {max(DIALECT.enums["MAV_FRAME"].keys())}

INT32_MIN, INT32_MAX = -(2**31), 2**31 - 1


def _scale(frame: int) -> float:
    """Factor between MISSION_ITEM (float) x/y and MISSION_ITEM_INT x/y for ``frame``."""
    if frame in GLOBAL_FRAMES:
        return GLOBAL_SCALE
    if frame in UNSCALED_FRAMES:
        return 1.0
    return LOCAL_SCALE


def _to_int32(value: float) -> int:
    """Round a scaled coordinate into int32, clamped (bad input must not raise)."""
    if not math.isfinite(value):
        return 0
    return max(INT32_MIN, min(INT32_MAX, int(round(value))))


@dataclass(frozen=True)
class MissionItem:
    """One mission item as MISSION_ITEM_INT carries it.

    ``x``/``y`` are lat/lon in degrees * 1e7 for global frames (local frames: metres
    * 1e4); ``z`` is the altitude in metres (relative or absolute as ``frame`` says).
    """

    seq: int
    frame: int
    command: int
    current: int
    autocontinue: int
    param1: float
    param2: float
    param3: float
    param4: float
    x: int
    y: int
    z: float
    mission_type: int = MAV_MISSION_TYPE_MISSION

    def to_msg(self, target_system: int, target_component: int) -> Any:
        """This item as a MISSION_ITEM_INT message addressed to the given target."""
        return DIALECT.MAVLink_mission_item_int_message(
            target_system, target_component, self.seq, self.frame, self.command,
            self.current, self.autocontinue, self.param1, self.param2, self.param3,
            self.param4, self.x, self.y, self.z, self.mission_type,
        )

    def to_legacy_msg(self, target_system: int, target_component: int) -> Any:
        """This item as a (deprecated, float) MISSION_ITEM message, for old GCSs."""
        s = _scale(self.frame)
        return DIALECT.MAVLink_mission_item_message(
            target_system, target_component, self.seq, self.frame, self.command,
            self.current, self.autocontinue, self.param1, self.param2, self.param3,
            self.param4, self.x / s, self.y / s, self.z, self.mission_type,
        )

    @classmethod
    def from_msg(cls, msg: Any) -> MissionItem:
        """The item a MISSION_ITEM_INT or legacy MISSION_ITEM message carries."""
        x, y = msg.x, msg.y
        if msg.get_type() == "MISSION_ITEM":
            s = _scale(msg.frame)
            x, y = _to_int32(x * s), _to_int32(y * s)
        return cls(
            seq=int(msg.seq), frame=int(msg.frame), command=int(msg.command),
            current=int(msg.current), autocontinue=int(msg.autocontinue),
            param1=float(msg.param1), param2=float(msg.param2), param3=float(msg.param3),
            param4=float(msg.param4), x=int(x), y=int(y), z=float(msg.z),
            mission_type=int(getattr(msg, "mission_type", 0) or 0),
        )

    @property
    def lat(self) -> float:
        """Latitude in degrees (global frames)."""
        return self.x / GLOBAL_SCALE

    @property
    def lon(self) -> float:
        """Longitude in degrees (global frames)."""
        return self.y / GLOBAL_SCALE


def waypoint(
    seq: int, lat: float, lon: float, alt_m: float, hold_s: float = 0, accept_radius_m: float = 0
) -> MissionItem:
    """A MAV_CMD_NAV_WAYPOINT at (lat, lon) degrees, ``alt_m`` above home.

    ``hold_s`` is the time to hold at the waypoint (s), ``accept_radius_m`` the radius
    within which it counts as reached (m; 0 lets the autopilot choose).
    """
    return MissionItem(
        seq=seq, frame=DIALECT.MAV_FRAME_GLOBAL_RELATIVE_ALT, command=DIALECT.MAV_CMD_NAV_WAYPOINT,
        current=0, autocontinue=1, param1=float(hold_s), param2=float(accept_radius_m),
        param3=0.0, param4=0.0, x=_to_int32(lat * GLOBAL_SCALE), y=_to_int32(lon * GLOBAL_SCALE),
        z=float(alt_m),
    )


def renumber(items: list[MissionItem] | tuple[MissionItem, ...]) -> list[MissionItem]:
    """The items with ``seq`` set to their position (0, 1, ...)."""
    return [replace(it, seq=i) for i, it in enumerate(items)]


# --- QGC WPL 110 (the text format of QGroundControl's old .waypoints and MAVProxy `wp load`)

WPL_HEADER = "QGC WPL 110"


class WplError(ValueError):
    """A QGC WPL file that cannot be read; the message names the line and the reason."""


def _wpl_line(lineno: int, line: str) -> MissionItem:
    fields = line.split()
    if len(fields) != 12:
        raise WplError(f"line {lineno}: expected 12 fields, got {len(fields)}")
    try:
        seq, current, frame, command = (int(f) for f in fields[:4])
        p1, p2, p3, p4, px, py, pz = (float(f) for f in fields[4:11])
        autocontinue = int(float(fields[11]))
    except ValueError as exc:
        raise WplError(f"line {lineno}: {exc}") from None
    if not all(math.isfinite(v) for v in (px, py, pz)):
        raise WplError(f"line {lineno}: coordinates must be finite")
    s = _scale(frame)
    return MissionItem(
        seq=seq, frame=frame, command=command, current=current, autocontinue=autocontinue,
        param1=p1, param2=p2, param3=p3, param4=p4, x=_to_int32(px * s), y=_to_int32(py * s), z=pz,
    )


def load_wpl(text: str) -> list[MissionItem]:
    """Parse QGC WPL 110 text (tab or space separated) into mission items.

    Raises ``WplError`` naming the line for anything malformed; blank lines and
    ``#`` comment lines are skipped.
    """
    lines = text.splitlines()
    if not lines or not lines[0].strip().startswith(WPL_HEADER):
        raise WplError(f"line 1: expected header {WPL_HEADER!r}")
    items = [
        _wpl_line(n, ln) for n, ln in enumerate(lines[1:], start=2)
        if ln.strip() and not ln.lstrip().startswith("#")  # MAVProxy writes # comments
    ]
    for i, it in enumerate(items):
        if it.seq != i:
            raise WplError(f"item {i}: sequence number {it.seq} out of order")
    return items


def _fmt(value: float) -> str:
    return f"{value:.8f}"


def dump_wpl(items: list[MissionItem] | tuple[MissionItem, ...]) -> str:
    """QGC WPL 110 text for ``items`` (what ``load_wpl`` and MAVProxy ``wp load`` read)."""
    rows = [WPL_HEADER]
    for it in items:
        s = _scale(it.frame)
        cols = [str(it.seq), str(it.current), str(it.frame), str(it.command)]
        cols += [_fmt(p) for p in (it.param1, it.param2, it.param3, it.param4)]
        cols += [_fmt(it.x / s), _fmt(it.y / s), _fmt(it.z), str(it.autocontinue)]
        rows.append("\t".join(cols))
    return "\n".join(rows) + "\n"


# --- addressing shared by both sides


def src_of(msg: Any) -> tuple[int, int]:
    """(system id, component id) of the sender, from the MAVLink header."""
    return int(msg.get_srcSystem()), int(msg.get_srcComponent())


def addressed_to(msg: Any, system_id: int, component_id: int) -> bool:
    """Whether ``msg`` targets this system and component (component 0 is broadcast).

    Mission messages are always targeted at one system (mavlink.io mission protocol),
    so target_system 0 is not taken as a broadcast here.
    """
    ts = getattr(msg, "target_system", None)
    tc = getattr(msg, "target_component", None)
    return ts == system_id and tc in (component_id, MAV_COMP_ID_ALL)


def mission_type_of(msg: Any) -> int:
    """The message's mission_type (0 when a MAVLink 1 sender left the extension out)."""
    return int(getattr(msg, "mission_type", 0) or 0)


def mission_ack(target: tuple[int, int], result: int, mission_type: int) -> Any:
    """A MISSION_ACK addressed to ``target`` (sysid, compid)."""
    return DIALECT.MAVLink_mission_ack_message(target[0], target[1], result, mission_type)


def result_name(result: int | None) -> str:
    """A MAV_MISSION_RESULT value as its enum name (for messages and logs)."""
    if result is None:
        return "none"
    entry = DIALECT.enums["MAV_MISSION_RESULT"].get(result)
    return entry.name if entry is not None else f"MAV_MISSION_RESULT({result})"
