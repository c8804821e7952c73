"""Issue 13, item 10: a ``tcp:`` endpoint whose server closes and comes back.

Before: the socket was registered with the selector once, so after pymavlink reconnected
(in line) 0 of 10 heartbeats were heard, and while the server was down one heartbeat
broadcast blocked the I/O thread for 2 s. Now the link reopens off the I/O thread,
sending to it meanwhile returns at once, and the new descriptor is registered.
"""
from __future__ import annotations

import os
import socket
import time

os.environ["MAVLINK20"] = "1"
from pymavlink.dialects.v20 import ardupilotmega as M  # noqa: E402

from gcs.edge.link import Links  # noqa: E402


def _server(port: int = 0) -> socket.socket:
    s = socket.socket(socket.AF_INET, socket.SOCK_STREAM)
    s.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
    s.bind(("127.0.0.1", port))
    s.listen(1)
    return s


def _heard(links: Links, seconds: float) -> int:
    n, end = 0, time.monotonic() + seconds
    while time.monotonic() < end:
        n += sum(1 for _, m in links.poll(0.02) if m.get_type() == "HEARTBEAT")
    return n


def _beat(conn: socket.socket, mav: M.MAVLink, n: int) -> None:
    for _ in range(n):
        conn.sendall(M.MAVLink_heartbeat_message(2, 3, 0x89, 3, 4, 3).pack(mav))
        time.sleep(0.01)


def test_a_tcp_link_comes_back_after_its_server_restarts_and_never_blocks_meanwhile() -> None:
    srv = _server()
    port = srv.getsockname()[1]
    links = Links()
    links.open("tcp", f"tcp:127.0.0.1:{port}")
    mav = M.MAVLink(None, srcSystem=1, srcComponent=1)
    conn, _ = srv.accept()
    try:
        _beat(conn, mav, 10)
        assert _heard(links, 0.5) == 10
        conn.close()  # the server goes away
        srv.close()
        _heard(links, 0.3)  # the link sees EOF and goes down
        t0 = time.monotonic()
        for _ in range(20):
            links.broadcast(M.MAVLink_heartbeat_message(6, 8, 0, 0, 4, 3))
        blocked_s = time.monotonic() - t0
        assert blocked_s < 0.1, f"sending to a down link blocked {blocked_s:.2f} s"
        srv = _server(port)  # it comes back
        srv.settimeout(5.0)
        end = time.monotonic() + 5.0
        while time.monotonic() < end:  # the I/O thread keeps polling; the reopener connects
            links.poll(0.05)
            srv.settimeout(0.05)
            try:
                conn, _ = srv.accept()
                break
            except TimeoutError:
                continue
        else:
            raise AssertionError("the link never reconnected")
        _heard(links, 0.3)  # the new descriptor is registered on the next poll
        _beat(conn, mav, 10)
        assert _heard(links, 0.8) == 10
        c = links.counters()
        assert c["downs"] == 1 and c["reconnects"] == 1 and c["send_errors"] >= 20, c
    finally:
        conn.close()
        srv.close()
        links.close()
