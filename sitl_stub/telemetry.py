"""Telemetry: which messages each vehicle streams, how often, and how each is built.

``StreamTable`` schedules every stream of every vehicle in two (N, M) arrays, so one
numpy comparison finds what is due across a whole swarm. Rates are in simulated time
and can be changed per vehicle and message id (MAV_CMD_SET_MESSAGE_INTERVAL). The
builders read the vehicle's state and return pymavlink messages; positions follow
ArduPilot: GLOBAL_POSITION_INT in 1e7 degrees and millimetres, LOCAL_POSITION_NED in
metres north-east-down from the scenario's home.
"""
from __future__ import annotations

import math
import struct
from dataclasses import dataclass
from typing import TYPE_CHECKING, Any

import numpy as np

from gcs.protocol.mission import DIALECT as M

if TYPE_CHECKING:
    from sitl_stub.vehicle import Vehicle


@dataclass(frozen=True)
class Stream:
    """A periodic message: its key, MAVLink message id and default rate (Hz, simulated time)."""

    key: str
    msg_id: int
    hz: float


STREAMS: tuple[Stream, ...] = (
    Stream("HEARTBEAT", M.MAVLINK_MSG_ID_HEARTBEAT, 1.0),
    Stream("GLOBAL_POSITION_INT", M.MAVLINK_MSG_ID_GLOBAL_POSITION_INT, 10.0),
    Stream("LOCAL_POSITION_NED", M.MAVLINK_MSG_ID_LOCAL_POSITION_NED, 10.0),
    Stream("ATTITUDE", M.MAVLINK_MSG_ID_ATTITUDE, 4.0),
    Stream("SYS_STATUS", M.MAVLINK_MSG_ID_SYS_STATUS, 1.0),
    Stream("RADIO_STATUS", M.MAVLINK_MSG_ID_RADIO_STATUS, 1.0),
    Stream("EXTENDED_SYS_STATE", M.MAVLINK_MSG_ID_EXTENDED_SYS_STATE, 1.0),
    Stream("GPS_RAW_INT", M.MAVLINK_MSG_ID_GPS_RAW_INT, 2.0),  # a replay's GPS status (ArduCopter SR_EXT_STAT 2 Hz)
    Stream("VFR_HUD", M.MAVLINK_MSG_ID_VFR_HUD, 2.0),
    Stream("MISSION_CURRENT", M.MAVLINK_MSG_ID_MISSION_CURRENT, 1.0),
    Stream("JAM_P", M.MAVLINK_MSG_ID_NAMED_VALUE_FLOAT, 2.0),
    Stream("JAM_N", M.MAVLINK_MSG_ID_NAMED_VALUE_FLOAT, 1.0),
)
KEYS = tuple(s.key for s in STREAMS)
MSG_IDS = frozenset(s.msg_id for s in STREAMS)
# golden-ratio offsets spread the vehicles' streams over each period (no bursts)
_PHI = (math.sqrt(5.0) - 1.0) / 2.0


JAM_KEYS = ("JAM_P", "JAM_N")  # the stub's own messages: a real ArduPilot or PX4 sends neither


class StreamTable:
    """Intervals and next due times (simulated s) of every stream of N vehicles.

    ``silent`` streams (keys) are never sent, not even when asked for: the scenario's
    ``radio.report_jam_p = false`` silences ``JAM_KEYS``, as on a real autopilot."""

    def __init__(self, n: int, start: float = 0.0, silent: tuple[str, ...] = ()) -> None:
        self.default = np.array([1.0 / s.hz for s in STREAMS])
        self.silent = frozenset(c for c, s in enumerate(STREAMS) if s.key in silent)
        self.default[list(self.silent)] = math.inf
        self.interval = np.tile(self.default, (n, 1))  # (N, M) s; inf: disabled
        phase = (np.arange(n)[:, None] * _PHI + np.arange(len(STREAMS))[None, :] * 0.37) % 1.0
        with np.errstate(invalid="ignore"):  # 0 * inf for a silent stream's phase
            self.next_due = start + np.where(np.isfinite(self.interval), phase * self.interval, math.inf)

    def sends(self, msg_id: int) -> bool:
        """Whether a message with ``msg_id`` is among what this swarm may send at all."""
        return any(s.msg_id == msg_id and c not in self.silent for c, s in enumerate(STREAMS)) or msg_id not in MSG_IDS

    def due(self, now: float) -> list[tuple[int, int]]:
        """(vehicle, stream) pairs due at ``now``, each re-armed one interval later."""
        rows, cols = np.nonzero(self.next_due <= now)
        if len(rows):
            due, iv = self.next_due[rows, cols], self.interval[rows, cols]
            # the next slot on the stream's own grid after now: a turn that comes late (a busy
            # CPU) costs no message, and a stream that fell far behind skips the missed slots
            # rather than bursting them out
            with np.errstate(invalid="ignore"):
                missed = np.where(np.isfinite(iv), np.floor((now - due) / iv), 0.0)
            self.next_due[rows, cols] = due + (missed + 1.0) * iv
        return list(zip(rows.tolist(), cols.tolist()))

    def next_time(self) -> float:
        """The earliest due time of any stream."""
        return float(self.next_due.min()) if self.next_due.size else math.inf

    def set_interval(self, i: int, msg_id: int, interval_us: float, now: float) -> bool:
        """MAV_CMD_SET_MESSAGE_INTERVAL: -1 disables, 0 restores the default; False if not streamed."""
        cols = [c for c, s in enumerate(STREAMS) if s.msg_id == msg_id and c not in self.silent]
        if not cols or math.isnan(interval_us):
            return False  # NaN would stop the stream and the loop's wait with it
        for c in cols:
            if interval_us < 0:
                self.interval[i, c] = math.inf
            else:
                self.interval[i, c] = self.default[c] if interval_us == 0 else max(interval_us * 1e-6, 1e-3)
            self.next_due[i, c] = now + min(self.interval[i, c], 1e12)
        return True

    def interval_us(self, i: int, msg_id: int) -> int | None:
        """The current interval (us) of ``msg_id`` on vehicle ``i``; -1 when disabled, None if unknown."""
        cols = [c for c, s in enumerate(STREAMS) if s.msg_id == msg_id and c not in self.silent]
        if not cols:
            return None
        iv = self.interval[i, cols[0]]
        return -1 if math.isinf(iv) else int(round(iv * 1e6))


# --- builders --------------------------------------------------------------------------
# ArduPilot reports these sensor bits present, enabled and healthy (a healthy copter).
_SENSORS = (M.MAV_SYS_STATUS_SENSOR_3D_GYRO | M.MAV_SYS_STATUS_SENSOR_3D_ACCEL | M.MAV_SYS_STATUS_SENSOR_3D_MAG
            | M.MAV_SYS_STATUS_SENSOR_ABSOLUTE_PRESSURE | M.MAV_SYS_STATUS_SENSOR_GPS
            | M.MAV_SYS_STATUS_SENSOR_MOTOR_OUTPUTS | M.MAV_SYS_STATUS_SENSOR_RC_RECEIVER
            | M.MAV_SYS_STATUS_AHRS | M.MAV_SYS_STATUS_SENSOR_BATTERY)


def _ms(now: float) -> int:
    return int(now * 1000.0) & 0xFFFFFFFF


def heartbeat(v: Vehicle, now: float) -> Any:
    """HEARTBEAT as ArduCopter sends it, or PX4 (autopilot 12; HEARTBEAT.hpp: every AUTO
    mode sets AUTO, STABILIZE and GUIDED_ENABLED)."""
    ap = v.ap
    base = M.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED | M.MAV_MODE_FLAG_STABILIZE_ENABLED
    if ap.MAV_AUTOPILOT == M.MAV_AUTOPILOT_PX4 and (ap.mode >> 16) & 0xFF == 4:
        base |= M.MAV_MODE_FLAG_AUTO_ENABLED | M.MAV_MODE_FLAG_GUIDED_ENABLED
    elif ap.mode in (3, 4, 6, 9):  # AUTO, GUIDED, RTL, LAND
        base |= M.MAV_MODE_FLAG_GUIDED_ENABLED
    if ap.armed:
        base |= M.MAV_MODE_FLAG_SAFETY_ARMED
    status = M.MAV_STATE_ACTIVE if ap.armed else M.MAV_STATE_STANDBY
    return M.MAVLink_heartbeat_message(M.MAV_TYPE_QUADROTOR, ap.MAV_AUTOPILOT, base, ap.mode, status, 3)


def global_position_int(v: Vehicle, now: float) -> Any:
    """GLOBAL_POSITION_INT: lat/lon 1e7 deg, alt mm (home at the autopilot's GROUND_AMSL_M), velocities cm/s NED."""
    w, i = v.world, v.i
    lat, lon = v.home.to_global(float(w.pos[i, 0]), float(w.pos[i, 1]))
    alt_mm = int(round(w.alt[i] * 1000.0))
    amsl_mm = alt_mm + int(round(v.ap.GROUND_AMSL_M * 1000.0))
    vx, vy = float(w.vel[i, 1]), float(w.vel[i, 0])  # north, east
    return M.MAVLink_global_position_int_message(
        _ms(now), int(round(lat * 1e7)), int(round(lon * 1e7)), amsl_mm, alt_mm,
        int(round(vx * 100)), int(round(vy * 100)), int(round(-w.vz[i] * 100)), _heading_cdeg(v),
    )


def local_position_ned(v: Vehicle, now: float) -> Any:
    """LOCAL_POSITION_NED: metres north, east, down from the scenario's home."""
    w, i = v.world, v.i
    return M.MAVLink_local_position_ned_message(
        _ms(now), float(w.pos[i, 1]), float(w.pos[i, 0]), -float(w.alt[i]),
        float(w.vel[i, 1]), float(w.vel[i, 0]), -float(w.vz[i]),
    )


def _heading_cdeg(v: Vehicle) -> int:
    return int(round(math.degrees(_yaw(v)) % 360.0 * 100)) % 36000


def _yaw(v: Vehicle) -> float:
    """Yaw (rad, from north, clockwise) along the velocity, or the last one when hovering."""
    vx, vy = float(v.world.vel[v.i, 0]), float(v.world.vel[v.i, 1])
    if vx * vx + vy * vy > 0.04:
        v.last_yaw = math.atan2(vx, vy)
    return v.last_yaw


def attitude(v: Vehicle, now: float) -> Any:
    """ATTITUDE: yaw along the track, a small pitch/roll from the speed."""
    w, i = v.world, v.i
    yaw = _yaw(v)
    speed = float(np.hypot(*w.vel[i]))
    pitch = -min(speed / max(float(w.speed[i]), 1e-3), 1.0) * math.radians(10.0)
    yaw_wrapped = math.atan2(math.sin(yaw), math.cos(yaw))
    return M.MAVLink_attitude_message(_ms(now), 0.0, pitch, yaw_wrapped, 0.0, 0.0, 0.0)


def sys_status(v: Vehicle, now: float) -> Any:
    """SYS_STATUS: healthy sensors, a battery draining with flight time, uplink drop rate."""
    remaining = max(0, 100 - int(v.flight_s / 12.0))  # ~20 min of flight
    mv = int(12600 + 4200 * remaining / 100)
    drop = int(round(v.link.rx_share_lost() * 10000))
    # ArduPilot sets the geofence health bit while no fence is breached (MAVProxy reads it)
    health = _SENSORS | M.MAV_SYS_STATUS_GEOFENCE
    return M.MAVLink_sys_status_message(_SENSORS, _SENSORS, health, 150, mv, 1000 if v.ap.armed else 50,
                                        remaining, drop, v.link.rx_lost & 0xFFFF, 0, 0, 0, 0)


def radio_status(v: Vehicle, now: float) -> Any:
    """RADIO_STATUS as the GCS-side SiK radio of the vehicle's link reports it (``sitl_stub.link``):
    rssi/noise its own, remrssi/remnoise the vehicle-side radio's, from the world's powers at
    the vehicle; rxerrors counts lost datagrams. Sent under the vehicle's sysid (the stub has
    one endpoint per link); a real SiK radio uses sysid 51, component 68 (the GCS takes both)."""
    w = v.world
    rssi, remrssi, noise, remnoise = v.link.radio_report(w.law, (float(w.pos[v.i, 0]), float(w.pos[v.i, 1])))
    return M.MAVLink_radio_status_message(rssi, remrssi, 100, noise, remnoise, v.link.rx_lost & 0xFFFF, 0)


def extended_sys_state(v: Vehicle, now: float) -> Any:
    """EXTENDED_SYS_STATE: the landed state."""
    return M.MAVLink_extended_sys_state_message(M.MAV_VTOL_STATE_UNDEFINED, v.ap.landed_state())


def gps_raw_int(v: Vehicle, now: float) -> Any:
    """GPS_RAW_INT: a 3D fix with 12 satellites."""
    w, i = v.world, v.i
    lat, lon = v.home.to_global(float(w.pos[i, 0]), float(w.pos[i, 1]))
    speed = float(np.hypot(*w.vel[i]))
    return M.MAVLink_gps_raw_int_message(int(now * 1e6), M.GPS_FIX_TYPE_3D_FIX, int(round(lat * 1e7)),
                                         int(round(lon * 1e7)), int(round(w.alt[i] * 1000)), 80, 120,
                                         int(speed * 100), _heading_cdeg(v), 12)


def vfr_hud(v: Vehicle, now: float) -> Any:
    """VFR_HUD: speeds, heading, altitude, climb."""
    w, i = v.world, v.i
    speed = float(np.hypot(*w.vel[i]))
    return M.MAVLink_vfr_hud_message(speed, speed, _heading_cdeg(v) // 100, 50 if v.ap.armed else 0,
                                     float(w.alt[i]), float(w.vz[i]))


def mission_current(v: Vehicle, now: float) -> Any:
    """MISSION_CURRENT: the item being flown."""
    return v.ap.mission_current_msg()


def jam_p(v: Vehicle, now: float) -> Any:
    """NAMED_VALUE_FLOAT JAM_P: the vehicle's own measurement of P (docs/MAVLINK.md)."""
    return M.MAVLink_named_value_float_message(_ms(now), b"JAM_P", v.link.measure(float(v.world.p_true[v.i])))


def jam_n(v: Vehicle, now: float) -> Any:
    """NAMED_VALUE_FLOAT JAM_N: packets per measurement window (0: not a window measurement)."""
    return M.MAVLink_named_value_float_message(_ms(now), b"JAM_N", float(v.link.window_packets()))


BUILDERS = (heartbeat, global_position_int, local_position_ned, attitude, sys_status, radio_status,
            extended_sys_state, gps_raw_int, vfr_hud, mission_current, jam_p, jam_n)
assert len(BUILDERS) == len(STREAMS)


# --- on request only -------------------------------------------------------------------
ARDUCOPTER_VERSION = (4 << 24) | (5 << 16) | (7 << 8) | M.FIRMWARE_VERSION_TYPE_OFFICIAL
CAPABILITIES = (M.MAV_PROTOCOL_CAPABILITY_MISSION_FLOAT | M.MAV_PROTOCOL_CAPABILITY_PARAM_FLOAT
                | M.MAV_PROTOCOL_CAPABILITY_MISSION_INT | M.MAV_PROTOCOL_CAPABILITY_COMMAND_INT
                | M.MAV_PROTOCOL_CAPABILITY_SET_POSITION_TARGET_GLOBAL_INT | M.MAV_PROTOCOL_CAPABILITY_MAVLINK2)
UID_BASE = 0x4A4D_0000_0000_0000  # "JM": the stub's vehicles, + sysid


def autopilot_version(v: Vehicle, now: float) -> Any:
    """AUTOPILOT_VERSION: ArduCopter 4.5.7, capabilities incl. MISSION_INT and MAVLINK2, uid per vehicle."""
    zeros8 = [0] * 8
    uid2 = list(struct.pack("<Q", UID_BASE + v.sysid)) + [0] * 10
    return M.MAVLink_autopilot_version_message(CAPABILITIES, ARDUCOPTER_VERSION, 0, 0, 0, zeros8, zeros8, zeros8,
                                               0x1209, 0x5741, UID_BASE + v.sysid, uid2)


def home_position(v: Vehicle, now: float) -> Any:
    """HOME_POSITION: the vehicle's launch point (ground level, 0 m AMSL)."""
    x, y = v.ap.launch
    lat, lon = v.home.to_global(x, y)
    amsl_mm = int(round(v.ap.GROUND_AMSL_M * 1000.0))
    return M.MAVLink_home_position_message(int(round(lat * 1e7)), int(round(lon * 1e7)), amsl_mm, y, x, 0.0,
                                           [1.0, 0.0, 0.0, 0.0], 0.0, 0.0, 0.0, int(now * 1e6))


class ProtocolVersionMessage(M.MAVLink_message):  # type: ignore[misc]
    """PROTOCOL_VERSION (id 300, common.xml): pymavlink's dialects leave it out, so it is packed here."""

    id = 300
    msgname = "PROTOCOL_VERSION"
    crc_extra = 217  # MAVLINK_MSG_ID_PROTOCOL_VERSION_CRC
    unpacker = struct.Struct("<HHH8B8B")

    def __init__(self, version: int = 200, min_version: int = 100, max_version: int = 200) -> None:
        M.MAVLink_message.__init__(self, self.id, self.msgname)
        self._fieldnames = ["version", "min_version", "max_version", "spec_version_hash", "library_version_hash"]
        self.version, self.min_version, self.max_version = version, min_version, max_version
        self.spec_version_hash = [0] * 8
        self.library_version_hash = [0] * 8

    def pack(self, mav: Any, force_mavlink1: bool = False) -> bytes:
        payload = self.unpacker.pack(self.version, self.min_version, self.max_version,
                                     *self.spec_version_hash, *self.library_version_hash)
        return self._pack(mav, self.crc_extra, payload, force_mavlink1=force_mavlink1)


def protocol_version(v: Vehicle, now: float) -> Any:
    """PROTOCOL_VERSION: MAVLink 2 (200), supporting 1 and 2."""
    return ProtocolVersionMessage()


ON_REQUEST = {
    M.MAVLINK_MSG_ID_AUTOPILOT_VERSION: autopilot_version,
    M.MAVLINK_MSG_ID_HOME_POSITION: home_position,
    300: protocol_version,
}
for _s, _b in zip(STREAMS, BUILDERS):
    ON_REQUEST.setdefault(_s.msg_id, _b)


def on_request(msg_id: int) -> Any:
    """The builder answering MAV_CMD_REQUEST_MESSAGE for ``msg_id``, or None."""
    return ON_REQUEST.get(msg_id)


