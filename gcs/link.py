"""MAVLink links: one pymavlink connection per configured endpoint, read through one selector.

A link is only a pipe of frames; it does not know which vehicles are behind it (the
swarm routes by system id). ``Links.poll`` waits on every link's file descriptor at
once and returns what arrived without blocking on any one of them; every raw frame in
and out is handed to ``on_frame(raw, wall_time, outgoing)`` (the .tlog sink).
"""
from __future__ import annotations

import os
import selectors
import time
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

# MAVLink 2 on the wire (MISSION_ITEM_INT's mission_type, signing): set before any
# pymavlink connection is made; the parser still reads MAVLink 1 frames.
os.environ["MAVLINK20"] = "1"
from pymavlink import mavutil  # noqa: E402

mavutil.set_dialect("ardupilotmega")

# MAV_COMP_ID_MISSIONPLANNER: the component id ground stations use.
GCS_COMPONENT = 190

FrameHook = Callable[[bytes, float, bool], None]


class LinkError(RuntimeError):
    """An endpoint that cannot be opened; one line naming it."""


@dataclass
class LinkStats:
    frames_in: int = 0
    frames_out: int = 0
    bad_frames: int = 0
    send_errors: int = 0


class Link:
    """One pymavlink connection (UDP, TCP or serial), used without blocking."""

    def __init__(self, label: str, url: str, source_system: int = 255, baud: int = 57600) -> None:
        self.label = label
        self.url = url
        self.stats = LinkStats()
        try:
            self.conn = mavutil.mavlink_connection(
                url, baud=baud, source_system=source_system, source_component=GCS_COMPONENT,
                autoreconnect=True, dialect="ardupilotmega",
            )
        except Exception as e:  # pymavlink raises many kinds here
            raise LinkError(f"endpoint {label}: cannot open {url}: {e}") from None
        self.conn.mav.robust_parsing = True

    def fileno(self) -> int | None:
        fd = getattr(self.conn, "fd", None)
        return fd if isinstance(fd, int) and fd >= 0 else None

    def read(self) -> list[Any]:
        """Every complete message buffered or waiting on the socket now (never blocks)."""
        out = []
        for _ in range(1000):
            try:
                msg = self.conn.recv_msg()
            except (OSError, ValueError):
                break
            if msg is None:
                break
            if msg.get_type() == "BAD_DATA":
                self.stats.bad_frames += 1
                continue
            self.stats.frames_in += 1
            out.append(msg)
        return out

    def send(self, msg: Any) -> bytes | None:
        """Pack and send one message; returns its bytes, or None when the OS refused it."""
        try:
            self.conn.mav.send(msg)
        except (OSError, ValueError):
            self.stats.send_errors += 1
            return None
        self.stats.frames_out += 1
        return bytes(msg.get_msgbuf())

    def close(self) -> None:
        try:
            self.conn.close()
        except Exception:
            pass


class Links:
    """All links, one selector over them."""

    def __init__(self, on_frame: FrameHook | None = None) -> None:
        self.links: dict[str, Link] = {}
        self.selector = selectors.DefaultSelector()
        self.on_frame = on_frame
        self._unselectable: list[Link] = []

    def open(self, label: str, url: str, source_system: int = 255, baud: int = 57600) -> Link:
        if label in self.links:
            raise LinkError(f"endpoint {label}: listed twice")
        link = Link(label, url, source_system, baud)
        self.links[label] = link
        fd = link.fileno()
        if fd is None:
            self._unselectable.append(link)
        else:
            self.selector.register(fd, selectors.EVENT_READ, link)
        return link

    def poll(self, timeout_s: float) -> list[tuple[Link, Any]]:
        """Wait up to ``timeout_s`` (wall) for frames on any link; return (link, message) pairs."""
        ready: list[Link] = list(self._unselectable)
        if self.selector.get_map():
            wait = 0.0 if ready else max(timeout_s, 0.0)
            ready += [key.data for key, _ in self.selector.select(wait)]
        elif not ready:
            time.sleep(max(timeout_s, 0.0))
        out = []
        for link in ready:
            for msg in link.read():
                if self.on_frame is not None:
                    self.on_frame(bytes(msg.get_msgbuf()), time.time(), False)
                out.append((link, msg))
        return out

    def send(self, label: str, msg: Any) -> None:
        link = self.links.get(label)
        if link is None:
            return
        raw = link.send(msg)
        if raw is not None and self.on_frame is not None:
            self.on_frame(raw, time.time(), True)

    def broadcast(self, msg: Any) -> None:
        """Send one message on every link (each packs its own copy: sequence numbers differ)."""
        for label in self.links:
            self.send(label, msg)

    @property
    def mav(self) -> Any:
        """A MAVLink encoder to build messages with (any link's: they share the dialect)."""
        return mavutil.mavlink

    def close(self) -> None:
        for link in self.links.values():
            link.close()
        self.selector.close()
