"""A stand-in for a thousand vehicles: replays pre-encoded MAVLink 2 telemetry over UDP.

``python -m gcs.bench.sender --vehicles N --seconds S --rate-scale K`` encodes S seconds
of every vehicle's streams (the stub's message mix and rates, ``sitl_stub.telemetry.STREAMS``,
each K times faster),
in time order, each vehicle with its own sequence numbers, then prints ``ready FRAMES
BYTES`` and obeys one command per stdin line:

- ``blast HOST PORT``: send every frame once, as fast as the socket takes them;
- ``paced HOST PORT``: send them on their own timetable (S wall seconds);
- ``dump FILE``: write the frames to FILE (a length-prefixed sequence) for in-process parsing;
- ``quit``.

Each command answers ``done SENT WALL_S``. Encoding happens before any timing.

A MAVLink system id is one byte (1..254 for vehicles; 255 is the GCS), so one MAVLink
network holds at most 254 vehicles: the traffic of 1,000 vehicles at 10 Hz is made as
250 system ids at 4x the rates (the same frames per second, the same message mix).
"""
from __future__ import annotations

import argparse
import math
import os
import socket
import struct
import sys
import time

os.environ.setdefault("MAVLINK20", "1")
from pymavlink.dialects.v20 import ardupilotmega as M  # noqa: E402

# (message builder index, Hz): the stub's streams (sitl_stub/telemetry.py STREAMS)
RATES_HZ = (1.0, 10.0, 10.0, 4.0, 1.0, 1.0, 1.0, 1.0, 2.0, 1.0, 2.0, 1.0)
HOME_LAT_E7, HOME_LON_E7 = 363725000, 1273604000


def _message(kind: int, sysid: int, t: float) -> object:
    ms = int(t * 1000) & 0xFFFFFFFF
    x, y = 5.0 * t + (sysid % 32) * 10.0, (sysid // 32) * 10.0
    lat, lon = HOME_LAT_E7 + int(y * 90), HOME_LON_E7 + int(x * 111)
    build = (
        lambda: M.MAVLink_heartbeat_message(M.MAV_TYPE_QUADROTOR, M.MAV_AUTOPILOT_ARDUPILOTMEGA, 209, 3, 4, 3),
        lambda: M.MAVLink_global_position_int_message(ms, lat, lon, 30000, 30000, 0, 500, 0, 9000),
        lambda: M.MAVLink_local_position_ned_message(ms, y, x, -30.0, 0.0, 5.0, 0.0),
        lambda: M.MAVLink_attitude_message(ms, 0.0, -0.17, 1.57, 0.0, 0.0, 0.0),
        lambda: M.MAVLink_sys_status_message(1, 1, 1, 150, 16000, 1000, 90, 0, 0, 0, 0, 0, 0),
        lambda: M.MAVLink_radio_status_message(200, 200, 100, 40, 40, 0, 0),
        lambda: M.MAVLink_extended_sys_state_message(0, 2),
        lambda: M.MAVLink_gps_raw_int_message(int(t * 1e6), 3, lat, lon, 30000, 80, 120, 500, 9000, 12),
        lambda: M.MAVLink_vfr_hud_message(5.0, 5.0, 90, 50, 30.0, 0.0),
        lambda: M.MAVLink_mission_current_message(1),
        lambda: M.MAVLink_named_value_float_message(ms, b"JAM_P", 0.01),
        lambda: M.MAVLink_named_value_float_message(ms, b"JAM_N", 100.0),
    )
    return build[kind]()


def encode(vehicles: int, seconds: float, rate_scale: float = 1.0) -> list[tuple[float, bytes]]:
    """Every frame of ``vehicles`` over ``seconds``: (send time s, bytes), time-ordered."""
    if not 1 <= vehicles <= 254:
        raise ValueError(f"--vehicles: MAVLink system ids are 1..254, got {vehicles}")
    events = []
    for sysid in range(1, vehicles + 1):
        phase = (sysid * 0.618034) % 1.0
        for kind, hz in enumerate(r * rate_scale for r in RATES_HZ):
            for j in range(int(math.floor(seconds * hz))):
                events.append(((j + phase) / hz, sysid, kind))
    events.sort()
    mavs = {s: M.MAVLink(None, srcSystem=s, srcComponent=1) for s in range(1, vehicles + 1)}
    return [(t, bytes(_message(kind, s, t).pack(mavs[s]))) for t, s, kind in events]


def _sent(sock: socket.socket, addr: tuple[str, int], buf: bytes) -> int:
    """1 if the datagram went out, 0 if the socket's buffer was full (a flood drops, it does not wait)."""
    try:
        sock.sendto(buf, addr)
    except BlockingIOError:
        return 0
    return 1


def blast(sock: socket.socket, addr: tuple[str, int], frames: list[tuple[float, bytes]]) -> int:
    return sum(_sent(sock, addr, buf) for _, buf in frames)


def paced(sock: socket.socket, addr: tuple[str, int], frames: list[tuple[float, bytes]]) -> int:
    t0, sent = time.monotonic(), 0
    for t, buf in frames:
        ahead = t - (time.monotonic() - t0)
        if ahead > 0.002:
            time.sleep(ahead)
        sent += _sent(sock, addr, buf)
    return sent


def dump(path: str, frames: list[tuple[float, bytes]]) -> int:
    with open(path, "wb") as f:
        for _, buf in frames:
            f.write(struct.pack("<H", len(buf)) + buf)
    return len(frames)


def main() -> int:
    ap = argparse.ArgumentParser(prog="python -m gcs.bench.sender", description=__doc__.splitlines()[0])
    ap.add_argument("--vehicles", type=int, default=250, help="system ids 1..N (at most 254)")
    ap.add_argument("--seconds", type=float, default=2.0, help="seconds of traffic to encode")
    ap.add_argument("--rate-scale", type=float, default=4.0, help="every stream this many times its stub rate")
    args = ap.parse_args()
    frames = encode(args.vehicles, args.seconds, args.rate_scale)
    sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    sock.setsockopt(socket.SOL_SOCKET, socket.SO_SNDBUF, 1 << 20)
    print(f"ready {len(frames)} {sum(len(b) for _, b in frames)}", flush=True)
    for line in sys.stdin:
        cmd = line.split()
        if not cmd or cmd[0] == "quit":
            break
        t0 = time.monotonic()
        if cmd[0] == "dump":
            n = dump(cmd[1], frames)
        else:
            addr = (cmd[1], int(cmd[2]))
            n = blast(sock, addr, frames) if cmd[0] == "blast" else paced(sock, addr, frames)
        print(f"done {n} {time.monotonic() - t0:.4f}", flush=True)
    return 0


if __name__ == "__main__":
    sys.exit(main())
