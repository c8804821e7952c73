"""Helpers for the GCS tests: real MAVLink frames, a lossy UDP relay, the stub as a process."""
from __future__ import annotations

import os
import socket
from typing import Any

os.environ["MAVLINK20"] = "1"
from pymavlink.dialects.v20 import ardupilotmega as M  # noqa: E402


class Radio:
    """Packs messages as one MAVLink sender (sysid/compid, running seq) and decodes them
    back, so tests feed the GCS what it would read off a socket."""

    def __init__(self, sysid: int, compid: int = 1) -> None:
        self.enc = M.MAVLink(None, srcSystem=sysid, srcComponent=compid)
        self.dec = M.MAVLink(None)
        self.dec.robust_parsing = True

    def frame(self, msg: Any) -> Any:
        raw = msg.pack(self.enc)
        self.enc.seq = (self.enc.seq + 1) % 256
        out = self.dec.parse_buffer(raw)
        assert out and len(out) == 1
        return out[0]

    def skip(self, n: int = 1) -> None:
        """Lose the next ``n`` frames (their sequence numbers are used up)."""
        self.enc.seq = (self.enc.seq + n) % 256


def heartbeat(custom_mode: int = 4, armed: bool = False) -> Any:
    base = M.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED | (M.MAV_MODE_FLAG_SAFETY_ARMED if armed else 0)
    return M.MAVLink_heartbeat_message(M.MAV_TYPE_QUADROTOR, M.MAV_AUTOPILOT_ARDUPILOTMEGA, base, custom_mode, 4, 3)


def position(t_s: float, lat: float, lon: float, alt_m: float = 30.0, vn: float = 0.0, ve: float = 0.0) -> Any:
    return M.MAVLink_global_position_int_message(int(t_s * 1000), int(lat * 1e7), int(lon * 1e7), int(alt_m * 1000),
                                                 int(alt_m * 1000), int(vn * 100), int(ve * 100), 0, 0)


def named(t_s: float, name: str, value: float) -> Any:
    return M.MAVLink_named_value_float_message(int(t_s * 1000), name.encode(), value)


def version(uid: int) -> Any:
    return M.MAVLink_autopilot_version_message(0, 0, 0, 0, 0, b"\0" * 8, b"\0" * 8, b"\0" * 8, 0, 0, uid, b"\0" * 18)
