"""Garbage datagrams, bad CRCs and frames from a second address, over real UDP.

None of them stops a vehicle or steals its stream; only a valid MAVLink frame moves
the stream to its sender (DESIGN: "replies to the address it last heard a valid
MAVLink frame from").
"""
from __future__ import annotations

import os
import socket

from tests.sitl_stub.helpers import M, Client, big_buffer, scenario, stub_running


def _junk(client: M.MAVLink) -> list[bytes]:
    hb = bytearray(M.MAVLink_heartbeat_message(6, 8, 0, 0, 0, 3).pack(client))
    bad_crc = bytes(hb[:-1]) + bytes([hb[-1] ^ 0x5A])
    bad_payload = bytearray(hb)
    bad_payload[10] ^= 0xFF
    truncated = bytes(hb[:8])
    huge_len = bytes([0xFD, 0xFF, 0, 0, 0, 255, 0, 0, 0, 0]) + os.urandom(40)
    v1_unknown = bytes([0xFE, 3, 0, 255, 0, 201, 1, 2, 3, 0x12, 0x34])
    bad_flags = bytes([0xFD, 9, 0x80]) + bytes(hb[3:])
    rand = [os.urandom(n) for n in (1, 7, 64, 280, 1400)]
    return [b"", bad_crc, bytes(bad_payload), truncated, huge_len, v1_unknown, bad_flags, *rand] * 5


def test_garbage_and_bad_crcs_neither_stop_a_vehicle_nor_steal_its_stream() -> None:
    sc = scenario(swarm={"vehicles": 1})
    with stub_running(sc, speed=10.0) as stub:
        a = Client(stub.ports[0])
        b = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        try:
            b.bind(("127.0.0.1", 0))
            big_buffer(b)
            b.settimeout(0.3)
            assert a.connect() is not None
            for datagram in _junk(M.MAVLink(None, srcSystem=200, srcComponent=1)):
                b.sendto(datagram, ("127.0.0.1", stub.ports[0]))
            msgs = a.collect(1.0)
            assert sum(m.get_type() == "GLOBAL_POSITION_INT" for m in msgs) > 50  # the stream stayed with a
            try:
                stolen = b.recv(2048)
            except TimeoutError:
                stolen = None
            assert stolen is None
            ack = a.command(1, M.MAV_CMD_REQUEST_MESSAGE, M.MAVLINK_MSG_ID_AUTOPILOT_VERSION)
            assert ack is not None and ack.result == M.MAV_RESULT_ACCEPTED  # and the vehicle still answers
            # a valid frame from b is a new ground station: the stream moves there
            a._last_hb = float("inf")  # a stays quiet from now on
            gcs_b = M.MAVLink(None, srcSystem=254, srcComponent=190)
            got = M.MAVLink(None)
            got.robust_parsing = True
            b.settimeout(1.0)
            data = None
            for _ in range(3):  # heartbeats at 1 Hz, as a ground station sends them, until the stream comes
                b.sendto(M.MAVLink_heartbeat_message(6, 8, 0, 0, 0, 3).pack(gcs_b), ("127.0.0.1", stub.ports[0]))
                try:
                    data = b.recv(2048)
                    break
                except TimeoutError:
                    continue
            assert data is not None, "the stream never moved to the new ground station"
            frames = got.parse_buffer(data) or []
            assert frames and frames[0].get_srcSystem() == 1
            a.collect(0.3)  # what was already on its way to a
            assert a.collect(0.5) == []
        finally:
            a.close()
            b.close()
