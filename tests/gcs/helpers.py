"""Helpers for the GCS tests: real MAVLink frames, a lossy UDP relay, the stub as a process."""
from __future__ import annotations

import os
import random
import select
import socket
import threading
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


class LossyRelay:
    """A UDP relay between a GCS and one vehicle port that drops each datagram with
    probability ``loss`` in either direction (seeded). The GCS sends to ``port``."""

    def __init__(self, target_port: int, loss: float, seed: int) -> None:
        self.rng = random.Random(seed)
        self.loss = loss
        self.target = ("127.0.0.1", target_port)
        self.front = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.front.bind(("127.0.0.1", 0))
        self.back = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.back.bind(("127.0.0.1", 0))
        self.port = self.front.getsockname()[1]
        self.client: tuple[str, int] | None = None
        self.dropped = 0
        self.passed = 0
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._loop, daemon=True)
        self._thread.start()

    def _loop(self) -> None:
        while not self._stop.is_set():
            ready, _, _ = select.select([self.front, self.back], [], [], 0.05)
            for s in ready:
                try:
                    data, addr = s.recvfrom(65535)
                except OSError:
                    continue
                if s is self.front:
                    self.client = addr
                    dest, out = self.target, self.back
                elif self.client is not None:
                    dest, out = self.client, self.front
                else:
                    continue
                if self.rng.random() < self.loss:
                    self.dropped += 1
                    continue
                self.passed += 1
                try:
                    out.sendto(data, dest)
                except OSError:
                    pass

    def close(self) -> None:
        self._stop.set()
        self._thread.join(2)
        self.front.close()
        self.back.close()
