"""Hostile input at the stub's sockets, over real UDP: absurd values, counted garbage, a flood.

Valid frames with absurd values (NaN or off-globe positions, a target system that is
not the vehicle, a mission of 65535 items) are refused and counted and leave the
vehicle sane: its position finite, its mission as it was. Each kind of garbage is
counted. A flood of 100,000 junk datagrams from another process and address does not
starve the real client's telemetry: the rate it keeps is printed (``-s``) and checked.
"""
from __future__ import annotations

import json
import math
import random
import socket
import subprocess
import sys
import time
from pathlib import Path

import pytest

from gcs.protocol.mission import MissionUpload, UploadCompleted, UploadFailed, waypoint
from sitl_stub import Stub
from tests.reliability.flood import SENDER  # the flood sender the GCS's flood test uses too
from tests.sitl_stub.helpers import M, Client, home_of, mission_through, scenario, stub_running, take_off

SC = scenario(swarm={"vehicles": 1})
NAN = float("nan")
FLOOD_DATAGRAMS = 100_000
KEPT_SHARE_MIN = 0.5  # the telemetry rate kept during the flood, as a share of the rate before


def _vehicle_sane(stub: Stub) -> dict[str, float]:
    v = stub.truth()["vehicles"]["1"]
    assert all(math.isfinite(v[k]) for k in ("x", "y", "alt_m")), v
    w = stub.world
    assert all(math.isfinite(float(x)) for x in (*w.goal[0], w.goal_alt[0], w.speed[0]))
    return v


def _ack(c: Client, cmd: int, *params: float) -> int | None:
    ack = c.command(1, cmd, *params, timeout=0.5, tries=2)
    return None if ack is None else int(ack.result)


def test_absurd_values_are_refused_counted_and_poison_nothing() -> None:
    home = home_of(SC)
    with stub_running(SC, speed=10.0) as stub:
        c = Client(stub.ports[0])
        try:
            assert c.connect() is not None
            take_off(c, 1, alt_m=10.0)
            items = mission_through(home, [(20.0, 0.0), (40.0, 0.0)], alt_m=10.0)
            assert any(isinstance(e, UploadCompleted) for e in c.transfer(MissionUpload(1, 1, items)))
            before = _vehicle_sane(stub)
            denied = M.MAV_RESULT_DENIED
            assert _ack(c, M.MAV_CMD_DO_REPOSITION, -1, 0, 0, NAN, NAN, NAN, 10.0) == denied
            assert _ack(c, M.MAV_CMD_DO_REPOSITION, -1, 0, 0, 0, 123.0, 500.0, 10.0) == denied
            assert _ack(c, M.MAV_CMD_DO_REPOSITION, -1, 0, 0, 0, home.lat, home.lon, 1e9) == denied
            assert _ack(c, M.MAV_CMD_SET_MESSAGE_INTERVAL, M.MAVLINK_MSG_ID_GLOBAL_POSITION_INT, NAN) == denied
            assert _ack(c, M.MAV_CMD_REQUEST_MESSAGE, NAN) == denied
            assert _ack(c, M.MAV_CMD_DO_SET_MODE, NAN, NAN) == denied
            assert _ack(c, M.MAV_CMD_DO_SET_MISSION_CURRENT, 1e12) == denied
            assert _ack(c, M.MAV_CMD_NAV_TAKEOFF, 0, 0, 0, 0, 0, 0, 1e30) == denied
            c.mav.command_int_send(1, 1, M.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT, M.MAV_CMD_DO_REPOSITION, 0, 0,
                                   -1, 0, 0, 0, 2_000_000_000, -2_000_000_000, 10.0)
            assert c.wait("COMMAND_ACK", 1.0, cond=lambda m: m.command == M.MAV_CMD_DO_REPOSITION).result == denied
            # GUIDED position targets: off the globe, and NaN altitude with an off-globe longitude
            assert _ack(c, M.MAV_CMD_DO_SET_MODE, M.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED, 4) == M.MAV_RESULT_ACCEPTED
            for lat_e7, lon_e7, alt in ((2_147_483_647, 0, 10.0), (0, -2_147_483_647, NAN)):
                c.mav.set_position_target_global_int_send(0, 1, 1, M.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT, 0b110111111000,
                                                          lat_e7, lon_e7, alt, 0, 0, 0, 0, 0, 0, 0, 0)
            # not this vehicle: targets 255 and 7; from system 0
            c.mav.command_long_send(255, 1, M.MAV_CMD_COMPONENT_ARM_DISARM, 0, 0, 21196, 0, 0, 0, 0, 0)
            c.mav.command_long_send(7, 1, M.MAV_CMD_COMPONENT_ARM_DISARM, 0, 0, 21196, 0, 0, 0, 0, 0)
            zero = M.MAVLink(None, srcSystem=0, srcComponent=0)
            c.conn.write(zero.command_long_encode(1, 1, M.MAV_CMD_COMPONENT_ARM_DISARM, 0, 0, 21196, 0, 0, 0, 0,
                                                  0).pack(zero))
            # a mission of 65535 items: NO_SPACE at once, nothing allocated
            c.mav.mission_count_send(1, 1, 65535, M.MAV_MISSION_TYPE_MISSION)
            ack = c.wait("MISSION_ACK", 1.0)
            assert ack is not None and ack.type == M.MAV_MISSION_NO_SPACE
            # a mission with an item off the globe is refused as a whole
            lat, lon = home.to_global(10.0, 0.0)
            bad = [items[0], waypoint(1, lat, lon, 10.0), waypoint(2, 91.0, lon, 10.0)]
            events = c.transfer(MissionUpload(1, 1, bad))
            assert any(isinstance(e, UploadFailed) for e in events), events
            c.collect(0.5)
            after = _vehicle_sane(stub)
            assert after["armed"] and after["mode"] == "GUIDED" and abs(after["alt_m"] - before["alt_m"]) < 3.0
            assert stub.vehicles[0].mission.items == tuple(items)
            n = stub.counters()["vehicles"]["1"]
            assert n["absurd_values"] >= 11 and n["not_for_me"] >= 2 and n["bad_source"] >= 1, n
            assert n["mission_refused"] >= 2 and n["handler_errors"] == 0, n
            assert c.wait("GLOBAL_POSITION_INT", 1.0) is not None
        finally:
            c.close()


def _no_magic(data: bytes) -> bytes:
    """Random bytes with no byte that could start a frame (0xFD, 0xFE)."""
    return data.replace(b"\xfd", b"\x00").replace(b"\xfe", b"\x01")


def _junk_kinds() -> dict[str, list[bytes]]:
    tx = M.MAVLink(None, srcSystem=200, srcComponent=1)
    hb = M.MAVLink_heartbeat_message(6, 8, 0, 0, 0, 3).pack(tx)
    rng = random.Random(6)
    return {
        "malformed": [_no_magic(rng.randbytes(rng.randrange(1, 300))) for _ in range(20)],
        "random": [rng.randbytes(rng.randrange(1, 1400)) for _ in range(20)],  # counted under whatever it resembles
        "bad_crc": [hb[:-1] + bytes([hb[-1] ^ 0x5A])] * 10,
        "truncated": [hb[:8]] * 10,
        "unknown_msgid": [bytes([0xFD, 3, 0, 0, 0, 200, 1, 0x39, 0x30, 0, 1, 2, 3, 0x12, 0x34])] * 10,
    }


def test_each_kind_of_garbage_is_counted_and_the_vehicle_keeps_serving() -> None:
    kinds = _junk_kinds()
    with stub_running(SC, speed=10.0) as stub:
        c = Client(stub.ports[0])
        s = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        try:
            assert c.connect() is not None
            for batch in kinds.values():
                for d in batch:
                    s.sendto(d, ("127.0.0.1", stub.ports[0]))
            c.collect(0.5)
            n = stub.counters()["vehicles"]["1"]
            lost = n["link_lost"]  # the jammed link may eat a few before they are parsed
            sent = sum(map(len, kinds.values()))
            assert n["datagrams"] >= sent and sent - lost <= n["invalid"] <= sent, n
            random_n = len(kinds["random"])
            for kind, batch in kinds.items():
                if kind != "random":
                    assert len(batch) - lost <= n[kind] <= len(batch) + random_n, (kind, n)
            assert c.wait("GLOBAL_POSITION_INT", 1.0) is not None
            total = stub.truth()["counters"]["total"]
            assert total["datagrams"] >= sum(map(len, kinds.values()))
        finally:
            s.close()
            c.close()


def _positions(c: Client, seconds: float, until: subprocess.Popen[str] | None = None) -> list[tuple[float, float]]:
    """(arrival monotonic s, stamped time_boot s) of each GLOBAL_POSITION_INT for ``seconds``, then while ``until`` runs."""
    got: list[tuple[float, float]] = []
    end = time.monotonic() + seconds
    while time.monotonic() < end or (until is not None and until.poll() is None):
        m = c.recv(0.05)
        if m is not None and m.get_type() == "GLOBAL_POSITION_INT":
            got.append((time.monotonic(), m.time_boot_ms / 1000.0))
    return got


def _rate(got: list[tuple[float, float]], t0: float, t1: float, speed: float) -> tuple[float, float]:
    """Per wall second in [t0, t1]: positions that arrived then, and positions the stub stamped then.

    The second counts what the vehicle sent during the window and the client received
    at any time (its socket buffer holds 4 MiB), so a client slowed by the shared CPU
    does not read as a stub that went quiet. The stub's clock is placed from the
    quickest arrival: wall = time_boot / speed + offset.
    """
    offset = min(a - tb / speed for a, tb in got)
    arrived = sum(t0 <= a <= t1 for a, _ in got)
    stamped = sum(t0 <= tb / speed + offset <= t1 for _, tb in got)
    return arrived / (t1 - t0), stamped / (t1 - t0)


@pytest.mark.reliability
def test_flood_of_junk_from_another_address_does_not_starve_telemetry(tmp_path: Path) -> None:
    pool_file = tmp_path / "pool.bin"
    pool = [d for batch in _junk_kinds().values() for d in batch]
    pool_file.write_bytes(b"".join(len(d).to_bytes(2, "little") + d for d in pool))
    with stub_running(SC, speed=10.0) as stub:
        c = Client(stub.ports[0])
        try:
            assert c.connect() is not None
            c.collect(0.3)
            b0 = time.monotonic()
            got = _positions(c, 1.5)
            b1 = time.monotonic()
            proc = subprocess.Popen([sys.executable, "-c", SENDER, str(stub.ports[0]), str(FLOOD_DATAGRAMS),
                                     str(pool_file)], stdout=subprocess.PIPE, text=True)
            try:
                got += _positions(c, 0.0, until=proc)
                out, _ = proc.communicate(timeout=30)
                got += _positions(c, 0.5)  # what was sent during the flood and is still queued
            finally:
                if proc.poll() is None:
                    proc.kill()
                    proc.wait(timeout=5)
            t0, t1 = map(float, out.split())
            _, rate_before = _rate(got, b0, b1, 10.0)
            arrived_during, rate_during = _rate(got, t0, t1, 10.0)
            counters = stub.counters()["total"]
            ack = c.command(1, M.MAV_CMD_REQUEST_MESSAGE, M.MAVLINK_MSG_ID_AUTOPILOT_VERSION)
            _vehicle_sane(stub)
        finally:
            c.close()
    shown = {k: v for k, v in counters.items() if v}
    print(f"\nflood: {FLOOD_DATAGRAMS} junk datagrams in {t1 - t0:.2f} s ({FLOOD_DATAGRAMS / (t1 - t0):,.0f}/s) "
          f"from one sender process; stub read {counters['datagrams']}, the kernel dropped the rest")
    print(f"telemetry (GLOBAL_POSITION_INT, nominal 100/s at --speed 10): before {rate_before:.1f}/s, "
          f"during {rate_during:.1f}/s ({rate_during / rate_before:.0%} kept; {arrived_during:.1f}/s were read "
          f"by the client within the flood, the rest just after)")
    print("counters: " + json.dumps(shown))
    assert ack is not None and ack.result == M.MAV_RESULT_ACCEPTED  # still answering after the flood
    assert counters["datagrams"] > 1000
    assert rate_during >= KEPT_SHARE_MIN * rate_before, (rate_before, rate_during)

