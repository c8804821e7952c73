"""The vehicle's side of MAVLink commands (COMMAND_LONG and COMMAND_INT), answered as its autopilot does.

ArduCopter refuses with MAV_RESULT_FAILED, PX4 with TEMPORARILY_REJECTED (``Autopilot.REFUSED``);
the mode numbers, the DO_REPOSITION flags and the altitudes' frames are the autopilot's
(``sitl_stub.autopilot``, ``sitl_stub.px4``).

Each handler takes the vehicle, the normalised ``Command`` and the simulated time and
returns a MAV_RESULT plus any messages the command asks for (a requested message goes
out right after its COMMAND_ACK). Unknown commands get MAV_RESULT_UNSUPPORTED.

Absurd arguments (NaN where a number is needed, lat/lon outside the globe, an altitude
beyond ``ALT_MAX_M``) are refused with MAV_RESULT_DENIED, as ArduPilot refuses a bad
location, and counted in the vehicle's ``counts["absurd_values"]``; nothing is changed.
"""
from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass
from typing import TYPE_CHECKING, Any

from gcs.protocol.mission import DIALECT as M
from sitl_stub import telemetry

if TYPE_CHECKING:
    from sitl_stub.vehicle import Vehicle

FORCE_MAGIC = 21196  # MAV_CMD_COMPONENT_ARM_DISARM param2: force (common.xml)
ACCEPTED, FAILED, DENIED = M.MAV_RESULT_ACCEPTED, M.MAV_RESULT_FAILED, M.MAV_RESULT_DENIED
UNSUPPORTED, REJECTED = M.MAV_RESULT_UNSUPPORTED, M.MAV_RESULT_TEMPORARILY_REJECTED


@dataclass(frozen=True)
class Command:
    """A command from COMMAND_LONG or COMMAND_INT; for COMMAND_INT ``p5``/``p6`` are degrees."""

    command: int
    params: tuple[float, float, float, float, float, float, float]
    frame: int = M.MAV_FRAME_GLOBAL_RELATIVE_ALT
    is_int: bool = False

    @classmethod
    def from_msg(cls, msg: Any) -> Command:
        """From a decoded COMMAND_LONG or COMMAND_INT."""
        if msg.get_type() == "COMMAND_INT":
            p = (msg.param1, msg.param2, msg.param3, msg.param4, msg.x / 1e7, msg.y / 1e7, msg.z)
            return cls(int(msg.command), tuple(float(v) for v in p), int(msg.frame), True)  # type: ignore[arg-type]
        p = (msg.param1, msg.param2, msg.param3, msg.param4, msg.param5, msg.param6, msg.param7)
        return cls(int(msg.command), tuple(float(v) for v in p))  # type: ignore[arg-type]


Result = tuple[int, list[Any]]
ALT_MAX_M = 10_000.0  # a target altitude above this (m, above home) is not a copter's


def int_param(x: float, lo: int = -(2**31), hi: int = 2**31 - 1) -> int | None:
    """``x`` as an integer parameter, or None when it is not finite or outside [lo, hi]."""
    if not math.isfinite(x) or not lo <= x <= hi:
        return None
    return int(x)


def plausible_location(lat: float, lon: float, alt_m: float) -> bool:
    """A target a vehicle may fly to: lat/lon on the globe, a finite altitude below ALT_MAX_M (NaN: keep)."""
    if not (math.isfinite(lat) and math.isfinite(lon) and -90.0 <= lat <= 90.0 and -180.0 <= lon <= 180.0):
        return False
    return math.isnan(alt_m) or (math.isfinite(alt_m) and abs(alt_m) <= ALT_MAX_M)


def _absurd(v: Vehicle) -> Result:
    v.counts["absurd_values"] += 1
    return DENIED, []


def _flag(x: float) -> bool:
    return math.isfinite(x) and round(x) == 1


def arm_disarm(v: Vehicle, c: Command, now: float) -> Result:
    force = math.isfinite(c.params[1]) and round(c.params[1]) == FORCE_MAGIC
    if _flag(c.params[0]):
        return (ACCEPTED if v.ap.arm(now) else v.ap.REFUSED), []
    return (ACCEPTED if v.ap.disarm(force) else v.ap.REFUSED), []


def takeoff(v: Vehicle, c: Command, now: float) -> Result:
    if math.isfinite(c.params[6]) and abs(c.params[6]) > ALT_MAX_M:
        return _absurd(v)
    return (ACCEPTED if v.ap.takeoff(c.params[6]) else v.ap.REFUSED), []


def do_set_mode(v: Vehicle, c: Command, now: float) -> Result:
    base, custom = int_param(c.params[0], 0, 255), int_param(c.params[1], 0)
    if base is None or custom is None:
        return _absurd(v)
    if not base & M.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED:
        return UNSUPPORTED, []
    mode = v.ap.command_mode(custom, c.params[2])  # PX4: main mode in param 2, sub mode in param 3
    return (ACCEPTED if v.ap.set_mode(mode, now) else v.ap.REFUSED), []


def mission_start(v: Vehicle, c: Command, now: float) -> Result:
    if not v.ap.items and not v.ap.START_WITHOUT_MISSION:
        return DENIED, []
    first = int(c.params[0]) if math.isfinite(c.params[0]) and c.params[0] > 0 else None
    return (ACCEPTED if v.ap.start_mission(now, first) else v.ap.REFUSED), []


def rtl(v: Vehicle, c: Command, now: float) -> Result:
    return (ACCEPTED if v.ap.set_mode(v.ap.RTL, now) else v.ap.REFUSED), []


def land(v: Vehicle, c: Command, now: float) -> Result:
    return (ACCEPTED if v.ap.set_mode(v.ap.LAND, now) else v.ap.REFUSED), []


def reposition(v: Vehicle, c: Command, now: float) -> Result:
    lat, lon = c.params[4], c.params[5]
    alt = v.ap.relative_alt(c.params[6], c.frame) if c.is_int else c.params[6]
    if not plausible_location(lat, lon, alt):
        return _absurd(v)
    refused = v.ap.reposition_flags(c.params[1])  # PX4: only with the change-mode flag
    if refused is not None:
        return refused, []
    if not v.ap.reposition(lat, lon, alt, now):
        return v.ap.REFUSED, []
    v.ap.reposition_speed(c.params[0])
    return ACCEPTED, []


def change_speed(v: Vehicle, c: Command, now: float) -> Result:
    return v.ap.change_speed(c.params[0], c.params[1]), []


def set_mission_current(v: Vehicle, c: Command, now: float) -> Result:
    seq = int_param(c.params[0], 0, 65535)
    if seq is None:
        return _absurd(v)
    if not v.ap.set_current(seq, now):
        return FAILED, []
    v.mission.current_seq = seq
    return ACCEPTED, []


def set_message_interval(v: Vehicle, c: Command, now: float) -> Result:
    msg_id = int_param(c.params[0], 0, 2**24 - 1)
    if msg_id is None or math.isnan(c.params[1]):
        return _absurd(v)
    ok = v.streams.set_interval(v.i, msg_id, c.params[1], now)
    return (ACCEPTED if ok else UNSUPPORTED), []


def get_message_interval(v: Vehicle, c: Command, now: float) -> Result:
    msg_id = int_param(c.params[0], 0, 2**24 - 1)
    if msg_id is None:
        return _absurd(v)
    iv = v.streams.interval_us(v.i, msg_id)
    return ACCEPTED, [M.MAVLink_message_interval_message(msg_id, 0 if iv is None else iv)]


def request_message(v: Vehicle, c: Command, now: float) -> Result:
    msg_id = int_param(c.params[0], 0, 2**24 - 1)
    if msg_id is None:
        return _absurd(v)
    build = telemetry.on_request(msg_id)
    if build is None or not v.streams.sends(msg_id):
        return UNSUPPORTED, []
    return ACCEPTED, [build(v, now)]


def _requesting(msg_id: int) -> Callable[[Vehicle, Command, float], Result]:
    def handler(v: Vehicle, c: Command, now: float) -> Result:
        return ACCEPTED, [telemetry.on_request(msg_id)(v, now)]

    return handler


HANDLERS: dict[int, Callable[[Vehicle, Command, float], Result]] = {
    M.MAV_CMD_COMPONENT_ARM_DISARM: arm_disarm,
    M.MAV_CMD_NAV_TAKEOFF: takeoff,
    M.MAV_CMD_DO_SET_MODE: do_set_mode,
    M.MAV_CMD_MISSION_START: mission_start,
    M.MAV_CMD_NAV_RETURN_TO_LAUNCH: rtl,
    M.MAV_CMD_NAV_LAND: land,
    M.MAV_CMD_DO_REPOSITION: reposition,
    M.MAV_CMD_DO_CHANGE_SPEED: change_speed,
    M.MAV_CMD_DO_SET_MISSION_CURRENT: set_mission_current,
    M.MAV_CMD_SET_MESSAGE_INTERVAL: set_message_interval,
    M.MAV_CMD_GET_MESSAGE_INTERVAL: get_message_interval,
    M.MAV_CMD_REQUEST_MESSAGE: request_message,
    M.MAV_CMD_REQUEST_AUTOPILOT_CAPABILITIES: _requesting(M.MAVLINK_MSG_ID_AUTOPILOT_VERSION),
    M.MAV_CMD_REQUEST_PROTOCOL_VERSION: _requesting(300),
    M.MAV_CMD_GET_HOME_POSITION: _requesting(M.MAVLINK_MSG_ID_HOME_POSITION),
}


REPEAT_WINDOW_S = 30.0  # a resent command within this much simulated time is a retransmission
_REQUESTS = frozenset({M.MAV_CMD_REQUEST_MESSAGE, M.MAV_CMD_REQUEST_AUTOPILOT_CAPABILITIES,
                       M.MAV_CMD_REQUEST_PROTOCOL_VERSION, M.MAV_CMD_GET_HOME_POSITION, M.MAV_CMD_GET_MESSAGE_INTERVAL})


def execute(v: Vehicle, msg: Any, now: float) -> list[Any]:
    """Run a COMMAND_LONG / COMMAND_INT; returns the COMMAND_ACK and any requested messages.

    A COMMAND_LONG resent with ``confirmation`` > 0 (its ACK was lost) is answered with
    the first result and not run twice: a second takeoff would otherwise be refused.
    """
    c = Command.from_msg(msg)
    key = (msg.get_srcSystem(), msg.get_srcComponent(), c)
    last = v.last_command
    if (getattr(msg, "confirmation", 0) > 0 and last is not None and last[0] == key
            and now - last[2] <= REPEAT_WINDOW_S and c.command not in _REQUESTS):
        result, extra = last[1], []
    else:
        result, extra = _run(v, c, now)
        v.last_command = (key, result, now)
    ack = M.MAVLink_command_ack_message(c.command, result, 0, 0, msg.get_srcSystem(), msg.get_srcComponent())
    return [ack, *extra]


def _run(v: Vehicle, c: Command, now: float) -> Result:
    handler = HANDLERS.get(c.command)
    if handler is None:
        return UNSUPPORTED, []
    if v.world.jammed[v.i]:
        return FAILED, []
    return handler(v, c, now)
