"""Signed MAVLink 2 at the stub, over real UDP with pymavlink ground stations as clients.

A stub set to require signatures serves a client signing with the swarm key (its
telemetry is signed, its commands and missions are accepted) and ignores an unsigned
client, a client with another key, and a captured signed datagram sent again later.
"""
from __future__ import annotations

import socket
import time
from collections.abc import Iterator

import pytest

from gcs.protocol.mission import MissionUpload, UploadCompleted
from gcs.protocol.signing import SigningConfig, timestamp_ticks
from tests.sitl_stub.helpers import M, Client, home_of, mission_through, scenario, stub_running
from sitl_stub import Stub

KEY = bytes.fromhex("5a" * 16 + "c3" * 16)
OTHER_KEY = bytes(32)
ARM = M.MAV_CMD_COMPONENT_ARM_DISARM
GUIDED = (M.MAV_CMD_DO_SET_MODE, M.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED, 4)
SC = scenario(swarm={"vehicles": 2})
FIGURES: dict[str, str] = {}


@pytest.fixture(scope="module")
def stub() -> Iterator[Stub]:
    with stub_running(SC, speed=10.0, signing=SigningConfig(KEY, require=True, link_id=7)) as s:
        yield s
    if FIGURES:
        print("\nsigning case                          result")
        for case, result in FIGURES.items():
            print(f"  {case:<40}{result}")


def signed_client(port: int, key: bytes = KEY, link_id: int = 1, sysid: int = 255) -> Client:
    """A ground station that signs with ``key`` and (pymavlink: no unsigned callback) drops unsigned frames."""
    c = Client(port, sysid=sysid)
    c.conn.setup_signing(key, sign_outgoing=True, allow_unsigned_callback=None, link_id=link_id)
    return c


def _armed(stub: Stub, sysid: int) -> bool:
    return bool(stub.truth()["vehicles"][str(sysid)]["armed"])


def _ok(ack: object) -> bool:
    return ack is not None and ack.result == M.MAV_RESULT_ACCEPTED  # type: ignore[attr-defined]


def _datagrams(c: Client, seconds: float) -> int:
    """Datagrams arriving at the client's socket in ``seconds`` (whatever pymavlink would make of them)."""
    sock, n = c.conn.port, 0
    end = time.monotonic() + seconds
    while (left := end - time.monotonic()) > 0:
        sock.settimeout(left)
        try:
            sock.recv(65535)
            n += 1
        except (TimeoutError, BlockingIOError):
            break
    return n


def _send_raw(port: int, data: bytes) -> None:
    s = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    try:
        s.sendto(data, ("127.0.0.1", port))
    finally:
        s.close()


def test_signed_client_gets_signed_telemetry_and_its_commands_and_mission_accepted(stub: Stub) -> None:
    c = signed_client(stub.ports[0])
    try:
        assert c.connect(timeout=5.0) is not None
        msgs = c.collect(0.5)
        assert sum(m.get_type() == "GLOBAL_POSITION_INT" for m in msgs) > 20
        # pymavlink with the key and no unsigned callback passes only frames whose signature it verified
        assert all(m._signed for m in msgs)
        assert {m._link_id for m in msgs} == {7}
        for cmd, *params in (GUIDED, (ARM, 1)):
            ack = c.command(1, cmd, *params)
            assert ack is not None and ack.result == M.MAV_RESULT_ACCEPTED
        assert _armed(stub, 1)
        items = mission_through(home_of(SC), [(10.0, 0.0), (20.0, 5.0)])
        events = c.transfer(MissionUpload(1, 1, items))
        assert any(isinstance(e, UploadCompleted) for e in events), events
        assert stub.vehicles[0].mission.items == tuple(items)
        ack = c.command(1, ARM, 0)  # disarm again, for the tests that follow
        assert ack is not None and ack.result == M.MAV_RESULT_ACCEPTED
        FIGURES["signed client: commands, mission"] = "accepted (ACK, state changed)"
    finally:
        c.close()


@pytest.mark.parametrize("kind", ["unsigned", "wrong key"])
def test_unsigned_or_wrongly_signed_commands_and_missions_are_ignored(stub: Stub, kind: str) -> None:
    before = stub.counters()["vehicles"]["2"]
    c = Client(stub.ports[1], sysid=250) if kind == "unsigned" else signed_client(stub.ports[1], OTHER_KEY, sysid=250)
    try:
        for _ in range(3):
            c.heartbeat()
        c.mav.command_long_send(2, 1, GUIDED[0], 0, *GUIDED[1:], 0, 0, 0, 0, 0)
        c.mav.command_long_send(2, 1, ARM, 0, 1, 0, 0, 0, 0, 0, 0)
        c.mav.mission_count_send(2, 1, 3, M.MAV_MISSION_TYPE_MISSION)
        # no ACK, no MISSION_REQUEST, no telemetry: not one datagram comes back (read below pymavlink)
        assert _datagrams(c, 1.0) == 0
        v = stub.vehicles[1]
        assert not _armed(stub, 2) and v.mission.items == () and not v.mission.receiving and v.peer is None
        after = stub.counters()["vehicles"]["2"]
        reason = "unsigned" if kind == "unsigned" else "bad_signature"
        assert after[reason] - before[reason] >= 6
        FIGURES[f"{kind} client: arm, MISSION_COUNT"] = f"ignored (no reply; {reason} +{after[reason] - before[reason]})"
    finally:
        c.close()


def test_replayed_signed_datagram_is_rejected_by_timestamp(stub: Stub) -> None:
    c = signed_client(stub.ports[0], link_id=2)
    try:
        assert c.connect(timeout=5.0) is not None
        assert _ok(c.command(1, *GUIDED))
        captured = c.mav.command_long_encode(1, 1, ARM, 0, 1, 0, 0, 0, 0, 0, 0).pack(c.mav)  # what an eavesdropper records
        c.mav.seq = (c.mav.seq + 1) % 256
        c.conn.write(captured)
        assert _ok(c.wait("COMMAND_ACK", 2.0, cond=lambda m: m.command == ARM)) and _armed(stub, 1)
        assert _ok(c.command(1, ARM, 0))
        assert not _armed(stub, 1)
        before = stub.counters()["vehicles"]["1"]["replayed"]
        time.sleep(0.3)
        _send_raw(stub.ports[0], captured)  # later, from another address
        assert c.wait("COMMAND_ACK", 1.0) is None
        assert not _armed(stub, 1)
        assert c.wait("GLOBAL_POSITION_INT", 1.0) is not None  # and the stream stayed with the client
        assert stub.counters()["vehicles"]["1"]["replayed"] == before + 1
        FIGURES["captured signed ARM, replayed"] = "rejected (replayed +1, still disarmed)"
    finally:
        c.close()


def test_validly_signed_frame_of_a_new_stream_older_than_a_minute_is_rejected(stub: Stub) -> None:
    old = M.MAVLink(None, srcSystem=251, srcComponent=190)
    old.signing.secret_key, old.signing.sign_outgoing, old.signing.link_id = KEY, True, 9
    old.signing.timestamp = timestamp_ticks(time.time() - 120.0)
    before = stub.counters()["vehicles"]["1"]["replayed"]
    _send_raw(stub.ports[0], old.command_long_encode(1, 1, ARM, 0, 1, 0, 0, 0, 0, 0, 0).pack(old))
    deadline = time.monotonic() + 2.0
    while stub.counters()["vehicles"]["1"]["replayed"] == before and time.monotonic() < deadline:
        time.sleep(0.02)
    assert stub.counters()["vehicles"]["1"]["replayed"] == before + 1
    assert not _armed(stub, 1)
    FIGURES["signed, new stream 2 min old"] = "rejected (replayed +1)"


def test_forged_frame_with_a_future_timestamp_does_not_lock_out_the_real_sender(stub: Stub) -> None:
    # pymavlink's own check records a stream's timestamp before it checks the signature;
    # the stub's does not, so a forgery cannot push the GCS's stream into the future
    c = signed_client(stub.ports[0], link_id=4)
    try:
        assert c.connect(timeout=5.0) is not None
        forger = M.MAVLink(None, srcSystem=255, srcComponent=190)
        forger.signing.secret_key, forger.signing.sign_outgoing, forger.signing.link_id = OTHER_KEY, True, 4
        forger.signing.timestamp = 2**48 - 10
        _send_raw(stub.ports[0], forger.command_long_encode(1, 1, ARM, 0, 1, 0, 0, 0, 0, 0, 0).pack(forger))
        time.sleep(0.2)
        ack = c.command(1, M.MAV_CMD_REQUEST_MESSAGE, M.MAVLINK_MSG_ID_AUTOPILOT_VERSION)
        assert ack is not None and ack.result == M.MAV_RESULT_ACCEPTED
        FIGURES["forged frame, future timestamp"] = "rejected; real sender still served"
    finally:
        c.close()


def test_signing_not_required_signs_outgoing_and_still_serves_an_unsigned_client() -> None:
    with stub_running(scenario(swarm={"vehicles": 1}), speed=10.0, signing=SigningConfig(KEY, require=False)) as s:
        c = Client(s.ports[0])
        try:
            assert c.connect(timeout=5.0) is not None
            assert _ok(c.command(1, *GUIDED))
            frames = c.collect(0.3)
            assert frames and all(m.get_header().incompat_flags & M.MAVLINK_IFLAG_SIGNED for m in frames)
            assert s.counters()["total"]["unsigned_allowed"] > 0
            FIGURES["unsigned client, signing not required"] = "accepted; replies signed"
        finally:
            c.close()


def test_key_never_appears_in_a_repr() -> None:
    cfg = SigningConfig(KEY, require=True)
    assert KEY.hex() not in repr(cfg) and KEY.hex()[:8] not in repr(cfg) and str(KEY) not in repr(cfg)
