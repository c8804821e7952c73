"""Simulation speed: simulated seconds per wall second of the stub, with 6 and 100 vehicles.

The stub runs in its own process at a high ``--speed`` (what it achieves is the
figure; the asked speed is the ceiling). One client socket sends a heartbeat to every
vehicle, so every vehicle streams its full telemetry to it, and reads the vehicles'
clock from their GLOBAL_POSITION_INT ``time_boot_ms``: simulated time advanced over
wall time elapsed, after a warm-up. The baseline is the asked speed.
"""
from __future__ import annotations

import os
import selectors
import socket
import struct
import time
from collections.abc import Callable
from typing import Any

from gcs.bench.stubproc import stub

os.environ.setdefault("MAVLINK20", "1")
MSG_ID_GLOBAL_POSITION_INT = 33
START_WAIT_S = 30.0


def _heartbeat() -> bytes:
    from pymavlink.dialects.v20 import ardupilotmega as m

    mav = m.MAVLink(None, srcSystem=255, srcComponent=190)
    return bytes(m.MAVLink_heartbeat_message(m.MAV_TYPE_GCS, m.MAV_AUTOPILOT_INVALID, 0, 0, 4, 3).pack(mav))


def _sim_time_s(d: bytes) -> float | None:
    """time_boot_ms of a MAVLink 2 GLOBAL_POSITION_INT frame (s), else None."""
    if len(d) >= 14 and d[0] == 0xFD and int.from_bytes(d[7:10], "little") == MSG_ID_GLOBAL_POSITION_INT:
        return struct.unpack_from("<I", d, 10)[0] / 1000.0
    return None


def _moved(first: tuple[float, float] | None, last: tuple[float, float] | None) -> bool:
    """Whether the vehicles' clock was seen at two different simulated times."""
    return first is not None and last is not None and last[0] > first[0]


def measure(vehicles: int, speed: float, wall_s: float) -> dict[str, Any]:
    """Run the stub ``wall_s`` wall seconds after its first telemetry; what it achieved."""
    with stub(vehicles, speed) as (proc, base):
        sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        sock.bind(("127.0.0.1", 0))
        sock.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, 4 << 20)
        sock.setblocking(False)
        sel = selectors.DefaultSelector()
        sel.register(sock, selectors.EVENT_READ)
        hb = _heartbeat()
        first: tuple[float, float] | None = None
        last: tuple[float, float] | None = None
        msgs, next_hb, end = 0, 0.0, time.monotonic() + START_WAIT_S
        deadline = end + wall_s + START_WAIT_S  # on a loaded machine: until the clock was seen to move
        try:
            while proc.poll() is None and (time.monotonic() < end or not _moved(first, last)) \
                    and time.monotonic() < deadline:
                now = time.monotonic()
                if now >= next_hb:
                    for i in range(vehicles):
                        sock.sendto(hb, ("127.0.0.1", base + i))
                    next_hb = now + 0.5
                for _ in sel.select(0.05):
                    while True:
                        try:
                            d = sock.recv(2048)
                        except BlockingIOError:
                            break
                        t = _sim_time_s(d)
                        if first is not None:
                            msgs += 1
                        if t is not None:
                            w = time.monotonic()
                            if first is None and t > 0.5:
                                first, end = (t, w), w + wall_s
                            elif first is not None:
                                last = (max(t, last[0]) if last else t, w)
        finally:
            sel.close()
            sock.close()
    if first is None or last is None or not _moved(first, last) or last[1] <= first[1]:
        raise RuntimeError(f"no telemetry from the stub of {vehicles} vehicles")
    dw = last[1] - first[1]
    return {"vehicles": vehicles, "asked_speed": speed, "sim_per_wall": round((last[0] - first[0]) / dw, 2),
            "msgs_per_s": round(msgs / dw)}


def run_simspeed(wall_s: float, say: Callable[[str], None] = lambda s: None) -> list[dict[str, Any]]:
    """The stub with 6 and with 100 vehicles, each clocked for ``wall_s`` wall seconds."""
    out = []
    for n in (6, 100):
        r = measure(n, 200.0 if n <= 6 else 50.0, wall_s)
        say(f"simspeed: {n} vehicles: {r['sim_per_wall']} simulated s per wall s (asked {r['asked_speed']})")
        out.append(r)
    return out
