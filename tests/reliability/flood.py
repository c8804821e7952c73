"""Flood measurement at a GCS link: real vehicle telemetry from one process, junk from another.

``measure_udpin_flood`` opens a ``udpin`` link (``gcs.edge.link.Links``), starts a talker
process that sends a vehicle's HEARTBEAT and GLOBAL_POSITION_INT (real pymavlink frames)
to it at ``TALK_HZ``, and a sender process that fires ``n`` junk datagrams (random
bytes, truncated and bad-CRC frames, unknown ids, absurd values) at the same port.
It returns the position rate the GCS received before and during the flood.
"""
from __future__ import annotations

import random
import subprocess
import sys
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from gcs.edge.link import Links
from gcs.fleet.swarm import Swarm
from models.world.geo import Home
from tests.edge.helpers import ROOT

TALK_HZ = 100.0
HOME = Home(36.3725, 127.3604, 0.0)

TALKER = r"""
import os, sys, time
os.environ["MAVLINK20"] = "1"
from pymavlink.dialects.v20 import ardupilotmega as M
import socket
port, seconds, hz = int(sys.argv[1]), float(sys.argv[2]), float(sys.argv[3])
mav = M.MAVLink(None, srcSystem=1, srcComponent=1)
s = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
t0 = time.monotonic(); k = 0
while time.monotonic() - t0 < seconds:
    t = time.monotonic() - t0
    if k % int(hz) == 0:
        s.sendto(M.MAVLink_heartbeat_message(2, 3, 0x89, 3, 4, 3).pack(mav), ("127.0.0.1", port))
    s.sendto(M.MAVLink_global_position_int_message(int(t * 1000), 363725000, 1273604000 + k, 30000, 30000,
             0, 500, 0, 0).pack(mav), ("127.0.0.1", port))
    k += 1
    time.sleep(max(0.0, t0 + k / hz - time.monotonic()))
"""

SENDER = r"""
import socket, sys, time
port, n, pool_file = int(sys.argv[1]), int(sys.argv[2]), sys.argv[3]
data = open(pool_file, "rb").read()
pool, k = [], 0
while k < len(data):
    size = int.from_bytes(data[k:k + 2], "little")
    pool.append(data[k + 2:k + 2 + size])
    k += 2 + size
s = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
t0 = time.monotonic()
for i in range(n):
    try:
        s.sendto(pool[i % len(pool)], ("127.0.0.1", port))
    except OSError:
        pass
print(t0, time.monotonic(), flush=True)
"""


def junk_pool(seed: int = 6) -> dict[str, list[bytes]]:
    """Each kind of garbage, as datagrams (real MAVLink framing where the kind needs one)."""
    import os

    os.environ["MAVLINK20"] = "1"
    from pymavlink.dialects.v20 import ardupilotmega as M

    rng = random.Random(seed)
    tx = M.MAVLink(None, srcSystem=7, srcComponent=1)
    hb = M.MAVLink_heartbeat_message(2, 3, 0x89, 3, 4, 3).pack(tx)
    zero = M.MAVLink(None, srcSystem=0, srcComponent=1)
    gcs_id = M.MAVLink(None, srcSystem=255, srcComponent=1)
    return {
        "random": [rng.randbytes(rng.randrange(1, 1400)) for _ in range(40)],
        "malformed": [rng.randbytes(rng.randrange(1, 300)).replace(b"\xfd", b"\0").replace(b"\xfe", b"\1")
                      for _ in range(20)],
        "bad_crc": [hb[:-1] + bytes([hb[-1] ^ 0x5A])] * 10,
        "truncated": [hb[:8]] * 10,
        "unknown_msgid": [bytes([0xFD, 3, 0, 0, 0, 7, 1, 0x39, 0x30, 0, 1, 2, 3, 0x12, 0x34])] * 10,
        "bad_source": [M.MAVLink_heartbeat_message(2, 3, 0x89, 3, 4, 3).pack(zero)] * 10,
        "fake_vehicle": [M.MAVLink_heartbeat_message(2, 3, 0x89, 3, 4, 3).pack(gcs_id)] * 10,
        "absurd_values": [M.MAVLink_global_position_int_message(1000, 2_000_000_000, -2_000_000_000, 30000, 30000,
                                                                0, 0, 0, 0).pack(tx),
                          M.MAVLink_named_value_float_message(1000, b"JAM_P", float("nan")).pack(tx),
                          M.MAVLink_mission_count_message(255, 190, 65535, 0).pack(tx)] * 4,
    }


@dataclass
class FloodResult:
    datagrams: int
    flood_s: float
    rate_before: float  # positions per wall second received before the flood
    rate_during: float  # positions sent during the flood and received (then or just after), per second
    counters: dict[str, int]
    vehicles: list[int]


def _read(links: Links, swarm: Swarm, got: list[tuple[float, float]], seconds: float,
          until: subprocess.Popen[str] | None = None) -> None:
    end = time.monotonic() + seconds
    while time.monotonic() < end or (until is not None and until.poll() is None):
        for link, msg in links.poll(0.02):
            now = time.monotonic()
            swarm.handle(msg, link.label, now)
            if msg.get_type() == "GLOBAL_POSITION_INT" and msg.get_srcSystem() == 1:
                got.append((now, msg.time_boot_ms / 1000.0))


def measure_udpin_flood(n: int, tmp: Path) -> FloodResult:
    """Flood a udpin link with ``n`` junk datagrams while a vehicle talks to it; see the module doc."""
    pool = [d for batch in junk_pool().values() for d in batch]
    pool_file = tmp / "pool.bin"
    pool_file.write_bytes(b"".join(len(d).to_bytes(2, "little") + d for d in pool))
    links = Links()
    link = links.open("in", "udpin:127.0.0.1:0")
    port = link.conn.port.getsockname()[1]
    swarm = Swarm(HOME)
    procs: list[subprocess.Popen[Any]] = []
    try:
        talker = subprocess.Popen([sys.executable, "-c", TALKER, str(port), "60", str(TALK_HZ)], cwd=ROOT)
        procs.append(talker)
        got: list[tuple[float, float]] = []
        _read(links, swarm, got, 1.0)  # the talker starts up
        b0 = time.monotonic()
        _read(links, swarm, got, 1.5)
        b1 = time.monotonic()
        sender = subprocess.Popen([sys.executable, "-c", SENDER, str(port), str(n), str(pool_file)],
                                  stdout=subprocess.PIPE, text=True, cwd=ROOT)
        procs.append(sender)
        _read(links, swarm, got, 0.0, until=sender)
        out, _ = sender.communicate(timeout=60)
        _read(links, swarm, got, 1.0)  # what was queued during the flood
        t0, t1 = map(float, out.split())
    finally:
        for p in procs:
            if p.poll() is None:
                p.kill()
                p.wait(5)
        counters = links.counters()
        links.close()
    offset = min(a - tb for a, tb in got)  # the talker's clock on this one: wall = time_boot + offset
    before = sum(b0 <= a <= b1 for a, _ in got) / (b1 - b0)
    during = sum(t0 <= tb + offset <= t1 for _, tb in got) / max(t1 - t0, 1e-3)
    return FloodResult(n, t1 - t0, before, during, counters, sorted(swarm.vehicles))
