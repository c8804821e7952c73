"""Issue 13, signing and spoofing at the GCS's links, over real UDP.

Under ``require_signing`` nothing unsigned reaches the swarm (radio frames included: a
forged RADIO_STATUS stream with jumping sequence numbers once drove a vehicle's P to
0.99); a ``udpin`` link learns clients only from validly signed frames, keeps few and
forgets silent ones; a signed frame captured on one link is a replay on every other; and
each link stamps its own signing link id.
"""
from __future__ import annotations

import os
import socket
import time

os.environ["MAVLINK20"] = "1"
from pymavlink.dialects.v20 import ardupilotmega as M  # noqa: E402

from gcs.edge import link as link_mod  # noqa: E402
from gcs.edge.link import LinkSigning, Links  # noqa: E402
from gcs.fleet.swarm import Swarm  # noqa: E402
from tests.reliability.flood import HOME  # noqa: E402

KEY = bytes(range(32))


def signed_mav(sysid: int = 1, link_id: int = 3) -> M.MAVLink:
    mav = M.MAVLink(None, srcSystem=sysid, srcComponent=1)
    mav.signing.secret_key, mav.signing.sign_outgoing, mav.signing.link_id = KEY, True, link_id
    mav.signing.timestamp = int((time.time() - 1420070400) * 100_000)
    return mav


def _udpin(n: int = 1, require: bool = True) -> tuple[Links, list[int]]:
    links = Links(signing=LinkSigning(KEY, require))
    ports = [links.open(f"in{i}", "udpin:127.0.0.1:0").conn.port.getsockname()[1] for i in range(n)]
    return links, ports


def _drain(links: Links, swarm: Swarm, seconds: float) -> list[tuple[str, object]]:
    got, end = [], time.monotonic() + seconds
    while time.monotonic() < end:
        for link, msg in links.poll(0.02):
            swarm.handle(msg, link.label, time.monotonic())
            got.append((link.label, msg))
    return got


def _send_and_drain(sock: socket.socket, frames: list[bytes], port: int, links: Links, swarm: Swarm) -> list:
    for d in frames:
        sock.sendto(d, ("127.0.0.1", port))
    return _drain(links, swarm, 0.2)


def _vehicle_frames(mav: M.MAVLink, t_ms: int) -> list[bytes]:
    return [M.MAVLink_heartbeat_message(2, 3, 0x89, 3, 4, 3).pack(mav),
            M.MAVLink_global_position_int_message(t_ms, 363725000, 1273604000, 30000, 30000, 0, 0, 0, 0).pack(mav)]


def test_unsigned_radio_frames_never_reach_the_swarm_under_require_signing() -> None:
    links, (port,) = _udpin()
    swarm = Swarm(HOME)
    s = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    good = signed_mav()
    forged = M.MAVLink(None, srcSystem=1, srcComponent=1)
    try:
        for d in _vehicle_frames(good, 1000):
            s.sendto(d, ("127.0.0.1", port))
        _drain(links, swarm, 0.2)
        for k in range(200):  # a forged radio stream whose sequence numbers jump by 50
            forged.seq = (k * 50) % 256
            s.sendto(M.MAVLink_radio_status_message(10, 10, 100, 5, 5, k, 0).pack(forged), ("127.0.0.1", port))
            s.sendto(M.MAVLink_radio_message(10, 10, 100, 5, 5, k, 0).pack(forged), ("127.0.0.1", port))
        got = _drain(links, swarm, 0.4)
        for d in _vehicle_frames(good, 1200):
            s.sendto(d, ("127.0.0.1", port))
        _drain(links, swarm, 0.2)
        c = links.counters()
    finally:
        s.close()
        links.close()
    assert [m for _, m in got if m.get_type() in ("RADIO_STATUS", "RADIO")] == []
    assert c["unsigned"] == 400 and c["unsigned_allowed"] == 0, c
    v = swarm.vehicles[1]
    assert v.link_loss < 0.1 and v.p < 0.1, (v.link_loss, v.p)


def test_udpin_learns_clients_only_from_signed_frames_and_bounds_them() -> None:
    links, (port,) = _udpin()
    link = links.links["in0"]
    swarm = Swarm(HOME)
    socks = [socket.socket(socket.AF_INET, socket.SOCK_DGRAM) for _ in range(40)]
    unsigned = M.MAVLink(None, srcSystem=1, srcComponent=1)
    try:
        for s in socks[:30]:  # anything unsigned, from 30 ports: no client
            s.sendto(M.MAVLink_heartbeat_message(2, 3, 0x89, 3, 4, 3).pack(unsigned), ("127.0.0.1", port))
            s.sendto(M.MAVLink_radio_status_message(1, 1, 1, 1, 1, 1, 1).pack(unsigned), ("127.0.0.1", port))
        _drain(links, swarm, 0.3)
        assert link.conn.clients == set()
        for i, s in enumerate(socks[30:]):  # validly signed, from 10 ports: the newest MAX_UDP_CLIENTS kept
            s.sendto(_vehicle_frames(signed_mav(sysid=1 + i), 1000)[0], ("127.0.0.1", port))
            _drain(links, swarm, 0.03)
        assert len(link.conn.clients) == link_mod.MAX_UDP_CLIENTS
        newest = {("127.0.0.1", s.getsockname()[1]) for s in socks[-link_mod.MAX_UDP_CLIENTS:]}
        assert link.conn.clients == newest
        later = time.time() + link_mod.UDP_CLIENT_SILENT_S + 1  # one more, after the rest fell silent
        link._learn_client(("127.0.0.1", 9), later)
        assert link.conn.clients == {("127.0.0.1", 9)}
    finally:
        for s in socks:
            s.close()
        links.close()


def test_a_signed_frame_captured_on_one_link_is_a_replay_on_another() -> None:
    links, (a, b) = _udpin(2)
    swarm = Swarm(HOME)
    s = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    frames = _vehicle_frames(signed_mav(), 1000)
    try:
        first = _send_and_drain(s, frames, a, links, swarm)
        second = _send_and_drain(s, frames, b, links, swarm)  # the same bytes, replayed at link B
        c = links.counters()
    finally:
        s.close()
        links.close()
    assert len(first) == 2 and second == [], (first, second)
    assert c["replayed"] == 2, c


def test_each_link_signs_with_its_own_link_id() -> None:
    links = Links(signing=LinkSigning(KEY, True, link_id=5))
    try:
        ids = [links.open(f"l{i}", "udpin:127.0.0.1:0").conn.mav.signing.link_id for i in range(3)]
    finally:
        links.close()
    assert ids == [5, 6, 7]
