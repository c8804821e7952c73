"""Shared helpers of the stub tests: free ports, a stub in a thread, a pymavlink client.

Everything here is real: UDP sockets on 127.0.0.1, MAVLink bytes from pymavlink.
Ports are found with gcs.app.run.free_port_block (an OS-picked base, bind-tested), and a stub that still
loses the race for one is simply started again elsewhere.
"""
from __future__ import annotations

import os
import socket
import time
from collections import Counter
from collections.abc import Iterator
from contextlib import ExitStack, contextmanager
from typing import Any

os.environ.setdefault("MAVLINK20", "1")  # before pymavlink.mavutil picks its dialect

from pymavlink import mavutil  # noqa: E402

from gcs.protocol.mission import DIALECT, MissionItem, waypoint  # noqa: E402
from gcs.app.run import free_port_block  # noqa: E402
from models.world.geo import Home  # noqa: E402
from models.world.scenario import Scenario, parse_scenario  # noqa: E402
from sitl_stub import PortInUseError, Stub, run  # noqa: E402

GCS_SYSID, GCS_COMPID = 255, 190
M = DIALECT


def scenario(**overrides: Any) -> Scenario:
    """A scenario from the defaults with top-level tables replaced, e.g. ``swarm={"vehicles": 1}``."""
    return parse_scenario(dict(overrides), "<test>")


def free_base_port(n: int) -> int:
    """A base port such that ``n`` consecutive UDP ports on 127.0.0.1 are free right now."""
    return free_port_block(n)


@contextmanager
def stub_running(sc: Scenario | None = None, speed: float = 10.0, **kw: Any) -> Iterator[Stub]:
    """``sitl_stub.run`` on a free consecutive port range (retried if another run takes it)."""
    sc = sc if sc is not None else Scenario()
    with ExitStack() as stack:
        for _ in range(10):
            try:
                stub = stack.enter_context(run(sc, base_port=free_base_port(sc.swarm.vehicles), speed=speed, **kw))
                break
            except PortInUseError:
                continue
        else:
            raise RuntimeError("could not start the stub on free ports")
        yield stub


def big_buffer(sock: socket.socket) -> None:
    """A 4 MiB receive buffer: a test client slowed by a busy machine must not drop what it is sent."""
    sock.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, 4 << 20)


class Client:
    """A ground station on one vehicle's port: pymavlink ``udpout``, heartbeats at 1 Hz (wall)."""

    def __init__(self, port: int, sysid: int = GCS_SYSID, compid: int = GCS_COMPID) -> None:
        self.conn = mavutil.mavlink_connection(f"udpout:127.0.0.1:{port}", source_system=sysid,
                                               source_component=compid, dialect="ardupilotmega")
        self.mav = self.conn.mav
        big_buffer(self.conn.port)
        self._last_hb = 0.0
        self.counts: Counter[str] = Counter()

    def close(self) -> None:
        self.conn.close()

    def heartbeat(self) -> None:
        self.mav.heartbeat_send(M.MAV_TYPE_GCS, M.MAV_AUTOPILOT_INVALID, 0, 0, 0)
        self._last_hb = time.monotonic()

    def recv(self, timeout: float = 0.2) -> Any:
        """The next message (or None), keeping the heartbeat going."""
        if time.monotonic() - self._last_hb > 1.0:
            self.heartbeat()
        msg = self.conn.recv_match(blocking=True, timeout=timeout)
        if msg is not None and msg.get_type() != "BAD_DATA":
            self.counts[msg.get_type()] += 1
            return msg
        return None

    def wait(self, kind: str, timeout: float = 5.0, cond: Any = None) -> Any:
        """The next message of type ``kind`` (satisfying ``cond``), or None after ``timeout`` wall s."""
        end = time.monotonic() + timeout
        while time.monotonic() < end:
            msg = self.recv(min(0.2, max(end - time.monotonic(), 0.01)))
            if msg is not None and msg.get_type() == kind and (cond is None or cond(msg)):
                return msg
        return None

    def connect(self, timeout: float = 5.0) -> Any:
        """Send heartbeats until the vehicle's heartbeat arrives; returns it."""
        end = time.monotonic() + timeout
        while time.monotonic() < end:
            self.heartbeat()
            hb = self.wait("HEARTBEAT", timeout=0.5)
            if hb is not None:
                return hb
        return None

    def collect(self, seconds: float) -> list[Any]:
        """Every message received during ``seconds`` wall seconds."""
        out, end = [], time.monotonic() + seconds
        while time.monotonic() < end:
            msg = self.recv(0.05)
            if msg is not None:
                out.append(msg)
        return out

    def command(self, target: int, cmd: int, *params: float, timeout: float = 1.0, tries: int = 4) -> Any:
        """COMMAND_LONG to ``target``, resent up to ``tries`` times as a GCS does; its COMMAND_ACK or None."""
        p = list(params) + [0.0] * (7 - len(params))
        for attempt in range(tries):
            self.mav.command_long_send(target, 1, cmd, attempt, *p)
            ack = self.wait("COMMAND_ACK", timeout, cond=lambda m: m.command == cmd)
            if ack is not None:
                return ack
        return None

    def request(self, target: int, kind: str, cmd: int, *params: float, timeout: float = 1.0,
                tries: int = 4, cond: Any = None) -> tuple[Any, Any]:
        """A command that asks for one message (REQUEST_MESSAGE and the like): (its COMMAND_ACK, the message
        of type ``kind``), asked again while the message does not come, as a GCS does (a lossy link
        loses the answer as often as the ACK: the paper's default jammer costs about 1 % at the start)."""
        ack = None
        for _ in range(tries):
            ack = self.command(target, cmd, *params, timeout=timeout, tries=tries)
            if ack is None or ack.result != M.MAV_RESULT_ACCEPTED:
                return ack, None
            msg = self.wait(kind, timeout, cond)
            if msg is not None:
                return ack, msg
        return ack, None

    def transfer(self, t: Any, timeout: float = 10.0) -> list[Any]:
        """Run a sans-IO mission transfer (gcs.protocol.mission) over this link; its events."""
        events: list[Any] = []
        for out in t.start(time.monotonic()):
            self.mav.send(out)
        end = time.monotonic() + timeout
        while not t.done and time.monotonic() < end:
            msg = self.recv(0.05)
            now = time.monotonic()
            outs = t.handle_message(msg, now) if msg is not None else []
            due = t.next_timer()
            if due is not None and now >= due:
                outs += t.handle_timer(now)
            for out in outs:
                self.mav.send(out)
            events += t.poll_events()
        return events + t.poll_events()


def mission_through(home: Home, points: list[tuple[float, float]], alt_m: float = 20.0,
                    radius_m: float = 2.0) -> list[MissionItem]:
    """Item 0 (home), then a NAV_WAYPOINT at each local point (x, y) in metres."""
    items = [waypoint(0, home.lat, home.lon, 0.0)]
    for k, (x, y) in enumerate(points, start=1):
        lat, lon = home.to_global(x, y)
        items.append(waypoint(k, lat, lon, alt_m, accept_radius_m=radius_m))
    return items


def home_of(sc: Scenario) -> Home:
    """The local frame's origin the stub uses (ground at 0 m AMSL)."""
    return Home(sc.home.lat, sc.home.lon, 0.0)


def take_off(c: Client, sysid: int, alt_m: float = 20.0) -> None:
    """GUIDED, arm, takeoff, asserting each COMMAND_ACK is ACCEPTED."""
    for cmd, params in ((M.MAV_CMD_DO_SET_MODE, (M.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED, 4)),
                        (M.MAV_CMD_COMPONENT_ARM_DISARM, (1,)),
                        (M.MAV_CMD_NAV_TAKEOFF, (0, 0, 0, 0, 0, 0, alt_m))):
        ack = c.command(sysid, cmd, *params)
        assert ack is not None and ack.result == M.MAV_RESULT_ACCEPTED, (cmd, ack)
