"""Hostile input at the GCS's sockets, over real UDP: garbage is counted and poisons nothing.

Random datagrams, truncated frames, bad CRCs, unknown message ids, and valid frames with
absurd values (positions off the globe, NaN measurements, system 0, a vehicle claiming
system 255, a 65535-item mission count) arrive at a ``udpin`` link beside a real vehicle's
stream: each kind is counted, no phantom vehicle appears, the vehicle's state stays
finite and on the globe, and the junk's address never becomes a client the GCS streams
to. A bounded flood from another process does not starve the vehicle's telemetry (the
rate kept is printed with ``-s``). A ``udpout`` link is connected to its vehicle, so
junk from anyone else never reaches the GCS at all.
"""
from __future__ import annotations

import math
import os
import random
import socket
import time
from pathlib import Path

import pytest

os.environ["MAVLINK20"] = "1"
from pymavlink import mavutil  # noqa: E402
from pymavlink.dialects.v20 import ardupilotmega as M  # noqa: E402

from gcs.edge.link import Links  # noqa: E402
from gcs.fleet.swarm import Swarm  # noqa: E402
from tests.reliability.flood import HOME, junk_pool, measure_udpin_flood  # noqa: E402
from tests.reliability.helpers import record, service, small_scenario, step_until, stub_process  # noqa: E402

FAST_FLOOD = 20_000
FLOOD = 100_000
# Telemetry kept during the flood, as a share of the rate before: the junk and the vehicle
# share one socket, so past what the GCS can parse (~30,000 datagrams per CPU second)
# the kernel drops both alike; starving would be a share near zero.
KEPT_SHARE_MIN = 0.25


def _udpin() -> tuple[Links, int]:
    links = Links()
    link = links.open("in", "udpin:127.0.0.1:0")
    return links, link.conn.port.getsockname()[1]


def _drain(links: Links, swarm: Swarm, seconds: float) -> int:
    n, end = 0, time.monotonic() + seconds
    while time.monotonic() < end:
        for link, msg in links.poll(0.02):
            swarm.handle(msg, link.label, time.monotonic())
            n += 1
    return n


def test_each_kind_of_garbage_is_counted_and_nothing_is_poisoned() -> None:
    links, port = _udpin()
    swarm = Swarm(HOME)
    vehicle = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    junk = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    mav = M.MAVLink(None, srcSystem=1, srcComponent=1)
    kinds = junk_pool()
    try:
        vehicle.sendto(M.MAVLink_heartbeat_message(2, 3, 0x89, 3, 4, 3).pack(mav), ("127.0.0.1", port))
        vehicle.sendto(M.MAVLink_global_position_int_message(1000, 363725000, 1273604000, 30000, 30000, 0, 0, 0, 0)
                       .pack(mav), ("127.0.0.1", port))
        _drain(links, swarm, 0.3)
        for batch in kinds.values():
            for d in batch:
                junk.sendto(d, ("127.0.0.1", port))
        _drain(links, swarm, 0.5)
        c = links.counters()
        clients = set(links.links["in"].conn.clients)
    finally:
        vehicle.close()
        junk.close()
        links.close()
    print("\ncounters: " + ", ".join(f"{k}={v}" for k, v in c.items() if v))
    for kind, batch in kinds.items():
        if kind != "random":
            assert c[kind] >= len(batch), (kind, c)
    assert c["frames_in"] == 2, c  # the vehicle's two frames, nothing of the junk
    assert c["datagrams"] == 2 + sum(map(len, kinds.values())), c
    assert sorted(swarm.vehicles) == [1], "a phantom vehicle appeared"
    fix = swarm.vehicles[1].fix
    assert fix is not None and math.isfinite(fix.x) and abs(fix.lat) <= 90 and abs(fix.lon) <= 180
    assert math.isfinite(swarm.vehicles[1].p) and 0.0 <= swarm.vehicles[1].p <= 1.0
    assert len(clients) == 1, clients  # only the vehicle's address: the GCS never streams to the junk's


def test_random_datagrams_never_decode_though_bare_pymavlink_passes_some() -> None:
    rng = random.Random(11)
    data = [rng.randbytes(rng.randrange(1, 600)) for _ in range(300)]
    bare = mavutil.mavlink.MAVLink(None)
    bare.robust_parsing = True
    passed = 0
    for d in data:
        bare.buf, bare.buf_index = bytearray(), 0
        passed += sum(1 for m in (bare.parse_buffer(d) or []) if m.get_type() != "BAD_DATA")
    links, port = _udpin()
    swarm = Swarm(HOME)
    s = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    try:
        for d in data:
            s.sendto(d, ("127.0.0.1", port))
        got = _drain(links, swarm, 0.5)
        c = links.counters()
    finally:
        s.close()
        links.close()
    print(f"\n300 random datagrams: bare pymavlink decoded {passed} 'messages', the GCS link {got}")
    assert got == 0 and not swarm.vehicles
    assert c["datagrams"] == len(data) and c["bad_frames"] >= len(data), c


def _flood_check(n: int, tmp: Path) -> None:
    r = measure_udpin_flood(n, tmp)
    kept = r.rate_during / r.rate_before
    print(f"\nflood at a udpin link: {r.datagrams} junk datagrams in {r.flood_s:.2f} s "
          f"({r.datagrams / r.flood_s:,.0f}/s); the link read {r.counters['datagrams']}, refused {r.counters['bad_frames']}; "
          f"vehicle telemetry before {r.rate_before:.1f}/s, during {r.rate_during:.1f}/s ({kept:.0%} kept)")
    record("flood", where="GCS udpin link", datagrams=r.datagrams, flood_s=round(r.flood_s, 2),
           before=round(r.rate_before, 1), during=round(r.rate_during, 1), kept=f"{kept:.0%}")
    assert r.vehicles == [1], r.vehicles
    assert r.counters["frames_in"] > 0 and r.counters["datagrams"] > 1000, r.counters
    assert kept >= KEPT_SHARE_MIN, (r.rate_before, r.rate_during)


def test_a_short_flood_does_not_starve_a_vehicles_telemetry(tmp_path: Path) -> None:
    _flood_check(FAST_FLOOD, tmp_path)


@pytest.mark.reliability
def test_a_flood_of_100k_datagrams_does_not_starve_a_vehicles_telemetry(tmp_path: Path) -> None:
    _flood_check(FLOOD, tmp_path)


def test_junk_at_a_udpout_link_from_another_address_never_arrives(tmp_path: Path) -> None:
    sc = small_scenario(n=1)
    pool = [d for batch in junk_pool().values() for d in batch]
    with stub_process(sc, tmp_path, 10.0) as stub:
        with service(sc, stub.base) as svc:
            assert step_until(svc, lambda: 1 in svc.swarm.vehicles, 15.0)
            link = next(iter(svc.links.links.values()))
            port = link.conn.port.getsockname()[1]
            s = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
            try:
                for _ in range(20):
                    for d in pool:
                        s.sendto(d, ("127.0.0.1", port))
            finally:
                s.close()
            before = svc.links.counters()["frames_in"]
            step_until(svc, lambda: False, 1.0)
            c = svc.links.counters()
    assert c["bad_frames"] == 0, c  # the kernel dropped all of it: the socket is connected to the vehicle
    assert c["frames_in"] > before, c  # and the vehicle kept talking
