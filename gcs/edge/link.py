"""MAVLink links: one pymavlink connection per configured endpoint, read through one selector.

A link is only a pipe of frames; it does not know which vehicles are behind it (the
swarm routes by system id). ``Links.poll`` waits on every link's file descriptor at
once and returns what arrived without blocking on any one of them; every raw frame in
and out is handed to ``on_frame(raw, wall_time, outgoing)`` (the .tlog sink).

A stream link (``tcp:``, serial) that goes down (EOF, reset, the device unplugged) is
reopened off the I/O thread (``gcs.edge.reconnect``); meanwhile what is sent to it is
dropped at once (counted in ``send_errors``), and the new descriptor is registered with
the selector when it opens (``Links.poll``; counted in ``reconnects``).

Hostile input (issue 6): UDP links read their datagrams here, not through pymavlink's
byte-by-byte parser: frames are cut by their header (``gcs.protocol.framing``), frames
of unknown ids and bad CRCs are dropped before decoding (pymavlink would pass unknown
ids unchecked), and decoded frames with absurd values or an impossible sender are
refused (``gcs.protocol.hostile``). Every refusal is counted (``Links.counters``). A ``udpout``
socket is connected to its peer, so the kernel drops datagrams from anyone else; a
``udpin`` socket learns a client address only from a valid (and, where required,
validly signed) frame, so junk cannot make the GCS send its stream elsewhere; it keeps
at most ``MAX_UDP_CLIENTS`` (the longest silent goes first) and forgets one silent for
``UDP_CLIENT_SILENT_S`` (issue 13: no leakage, no amplification, no growth). At most
``MAX_DATAGRAMS_PER_POLL`` datagrams are read per link per poll: a flooded link cannot
starve the others.

Signing (MAVLink 2): with a ``SigningConfig`` every frame sent is signed; a link that
requires signing refuses unsigned, wrongly signed and replayed frames (counted), radio
frames (RADIO_STATUS, RADIO) included: nothing unsigned reaches the swarm. Every link
checks replays against one table of streams (link id, sysid, compid), so a frame
captured on one link is refused on another; each link stamps its own link id
(``signing_link_id`` + its index), since each keeps its own timestamp counter and a
vehicle that hears two of them must not take the lagging one's frames for replays. The
key lives only in the pymavlink signing state; nothing here prints it.
"""
from __future__ import annotations

import os
import selectors
import socket
import time
from typing import Any

# MAVLink 2 on the wire (MISSION_ITEM_INT's mission_type, signing): set before any
# pymavlink connection is made; the parser still reads MAVLink 1 frames.
os.environ["MAVLINK20"] = "1"
from pymavlink import mavutil  # noqa: E402

from gcs.edge.link_types import FrameHook, LinkError, LinkSigning, LinkStats  # noqa: E402,F401 (re-exported)
from gcs.edge.reconnect import LinkDown, Reopener  # noqa: E402
from gcs.protocol.hostile import absurd  # noqa: E402
from gcs.protocol import framing, signing  # noqa: E402

mavutil.set_dialect("ardupilotmega")

# MAV_COMP_ID_MISSIONPLANNER: the component id ground stations use.
GCS_COMPONENT = 190
# Datagrams (UDP) or messages (stream links) read from one link per poll.
MAX_DATAGRAMS_PER_POLL = 256
# Receive buffer asked for on UDP sockets (bytes; the kernel caps it at net.core.rmem_max):
# the default ~200 KB overflows when the GCS's thread is descheduled for ~40 ms at 35,000 msg/s.
UDP_RCVBUF_BYTES = 4 << 20
# A udpin link sends to at most this many client addresses, each heard from within the last
# UDP_CLIENT_SILENT_S wall seconds.
MAX_UDP_CLIENTS = 8
UDP_CLIENT_SILENT_S = 30.0

class Link:
    """One pymavlink connection (UDP, TCP or serial), used without blocking."""

    def __init__(self, label: str, url: str, source_system: int = 255, baud: int = 57600,
                 sign: signing.SigningConfig | None = None,
                 streams: dict[tuple[int, int, int], int] | None = None) -> None:
        self.label = label
        self.url = url
        self.stats = LinkStats()
        self._open_args = (baud, source_system)
        self._sign, self._streams = sign, streams
        self.signing_stats: signing.SigningStats | None = None
        self.require_signing = bool(sign and sign.require)
        try:
            self.conn = self._open()
        except Exception as e:  # pymavlink raises many kinds here
            raise LinkError(f"endpoint {label}: cannot open {url}: {e}") from None
        self.udp = isinstance(self.conn, mavutil.mavudp)
        self.reopener: Reopener | None = None  # set while a stream link is down
        if self.udp:
            self._prepare_udp()

    def _open(self, retries: int = 3) -> Any:
        """A new pymavlink connection to ``url``, signing as configured (pymavlink's inline
        reconnect off: a stream that fails raises ``LinkDown`` here instead)."""
        baud, source_system = self._open_args
        if retries == 0 and self.url.startswith("tcp:"):  # a reopen: one quiet try, no sleeps
            conn = _OneTryTcp(self.url[4:], source_system=source_system, source_component=GCS_COMPONENT)
        else:
            conn = mavutil.mavlink_connection(self.url, baud=baud, source_system=source_system,
                                              source_component=GCS_COMPONENT, autoreconnect=False,
                                              dialect="ardupilotmega", retries=retries)
        conn.mav.robust_parsing = True
        if hasattr(conn, "handle_eof"):
            conn.handle_eof = conn.handle_disconnect = _raise_down
        if self._sign is not None:
            self.signing_stats = signing.configure(conn.mav, self._sign, time.time(), self._streams,
                                                   self.signing_stats)
        return conn

    def _went_down(self) -> None:
        """The stream failed: close it, reopen it in the background (``revive`` takes it up)."""
        self.stats.downs += 1
        try:
            self.conn.close()
        except Exception:  # noqa: BLE001 - closing a broken endpoint
            pass
        self.reopener = Reopener(lambda: self._open(retries=0), self.label)

    def revive(self) -> bool:
        """Install the reopened connection, if there is one now; True when a new one was."""
        conn = self.reopener.take() if self.reopener is not None else None
        if conn is None:
            return False
        self.conn, self.reopener = conn, None
        self.stats.reconnects += 1
        return True

    def _prepare_udp(self) -> None:
        sock = self.conn.port
        try:
            sock.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, UDP_RCVBUF_BYTES)
        except OSError:
            pass
        if not self.conn.udp_server and not self.conn.broadcast:
            try:  # only the peer's datagrams reach a connected UDP socket
                host, port = self.conn.destination_addr
                sock.connect((socket.gethostbyname(host), port))
            except OSError:
                pass  # not resolvable now: stays unconnected, frames are still screened

    def fileno(self) -> int | None:
        if self.reopener is not None:
            return None
        fd = getattr(self.conn, "fd", None)
        return fd if isinstance(fd, int) and fd >= 0 else None

    def read(self, wall_s: float | None = None) -> list[Any]:
        """Messages waiting now (never blocks), at most ``MAX_DATAGRAMS_PER_POLL`` datagrams' worth."""
        if self.reopener is not None:
            return []
        if self.signing_stats is not None:
            signing.advance(self.conn.mav, time.time() if wall_s is None else wall_s)
        return self._read_udp() if self.udp else self._read_stream()

    def _read_stream(self) -> list[Any]:
        out = []
        for _ in range(MAX_DATAGRAMS_PER_POLL):
            try:
                msg = self.conn.recv_msg()
            except (OSError, LinkDown):  # EOF, reset, a serial device gone
                self._went_down()
                break
            except ValueError:
                break
            if msg is None:
                break
            m = self._accept(msg)
            if m is not None:
                out.append(m)
        else:
            self.stats.capped_polls += 1
        return out

    def _read_udp(self) -> list[Any]:
        out: list[Any] = []
        sock = self.conn.port
        for _ in range(MAX_DATAGRAMS_PER_POLL):
            try:
                data, addr = sock.recvfrom(65535)
            except OSError:  # nothing left (BlockingIOError), or the peer's port is closed (ICMP)
                return out
            self.stats.datagrams += 1
            good, reasons = framing.split(data, self._screen)
            if reasons:
                for r in (reasons if len(reasons) == 1 else _once_per_datagram(reasons)):
                    self.stats.refuse(r)
            msgs = [m for m in (self._decode(f) for f in good) if m is not None]
            if msgs and self.conn.udp_server:
                self._learn_client(addr, time.time())
            out += msgs
        self.stats.capped_polls += 1
        return out

    def _learn_client(self, addr: Any, now_s: float) -> None:
        """Send to ``addr`` from now on (it sent a valid frame); forget silent and surplus clients."""
        alive = self.conn.clients_last_alive
        alive[addr] = now_s
        for a in [a for a, t in alive.items() if now_s - t > UDP_CLIENT_SILENT_S]:
            del alive[a]
        while len(alive) > MAX_UDP_CLIENTS:
            del alive[min(alive, key=alive.__getitem__)]
        self.conn.clients = set(alive)

    @staticmethod
    def _screen(frame: bytes) -> str | None:
        return framing.screen(frame, _MAP, _crc)

    def _decode(self, frame: bytes) -> Any:
        """One whole, CRC-valid frame through pymavlink (signature check included)."""
        mav = self.conn.mav
        mav.buf, mav.buf_index, mav.expected_length = bytearray(), 0, mavutil.mavlink.HEADER_LEN_V1 + 2
        try:
            msgs = mav.parse_buffer(frame) or []
        except Exception:  # whatever arrives, the GCS keeps running
            msgs = []
        if len(msgs) != 1:
            self.stats.refuse("malformed")
            return None
        return self._accept(msgs[0])

    def _accept(self, msg: Any) -> Any:
        """The message, or None (counted) when it is junk, unsigned where required, or absurd."""
        kind = msg.get_type()
        if kind == "BAD_DATA":
            reason = str(getattr(msg, "reason", ""))
            if "signature" in reason:  # counted by kind in signing_stats (unsigned, bad, replayed)
                self.stats.bad_frames += 1
            else:
                self.stats.refuse("bad_crc" if "CRC" in reason else "malformed")
            return None
        if kind.startswith("UNKNOWN_"):
            self.stats.refuse("unknown_msgid")
            return None
        why = absurd(msg)
        if why is not None:
            self.stats.refuse(why)
            return None
        self.stats.frames_in += 1
        return msg

    def send(self, msg: Any) -> bytes | None:
        """Pack and send one message; returns its bytes, or None when the OS refused it or
        the link is down (never blocks)."""
        if self.reopener is not None:
            self.stats.send_errors += 1
            return None
        try:
            self.conn.mav.send(msg)
        except LinkDown:
            self.stats.send_errors += 1
            self._went_down()
            return None
        except (OSError, ValueError):
            self.stats.send_errors += 1
            return None
        self.stats.frames_out += 1
        return bytes(msg.get_msgbuf())

    def close(self) -> None:
        if self.reopener is not None:
            self.reopener.stop()
        try:
            self.conn.close()
        except Exception:
            pass


class _OneTryTcp(mavutil.mavtcp):
    """pymavlink's TCP link, connecting once without its retries, sleeps and prints."""

    def do_connect(self) -> None:
        self.port = socket.create_connection(self.destination_addr, timeout=2.0)
        self.port.setblocking(False)
        self.port.setsockopt(socket.SOL_TCP, socket.TCP_NODELAY, 1)


def _raise_down() -> None:
    raise LinkDown("endpoint closed")


def _once_per_datagram(reasons: list[str]) -> list[str]:
    """Frame refusals as they are, but junk ("malformed", "truncated") once per datagram."""
    junk = [r for r in ("malformed", "truncated") if r in reasons]
    return junk + [r for r in reasons if r not in ("malformed", "truncated")]


_MAP = mavutil.mavlink.mavlink_map


def _crc(data: bytes) -> int:
    return int(mavutil.mavlink.x25crc(data).crc)


class Links:
    """All links, one selector over them."""

    def __init__(self, on_frame: FrameHook | None = None, signing: LinkSigning | None = None) -> None:
        self.links: dict[str, Link] = {}
        self.selector = selectors.DefaultSelector()
        self.on_frame = on_frame
        self.signing = signing
        self._unselectable: list[Link] = []
        self._turn = 0
        self._streams: dict[tuple[int, int, int], int] = {}  # signing replay table, every link's
        self._fds: dict[str, int] = {}  # link label -> descriptor registered with the selector

    def open(self, label: str, url: str, source_system: int = 255, baud: int = 57600) -> Link:
        if label in self.links:
            raise LinkError(f"endpoint {label}: listed twice")
        sign = self.signing.for_link(label, len(self.links)) if self.signing is not None else None
        link = Link(label, url, source_system, baud, sign, self._streams)
        self.links[label] = link
        fd = link.fileno()
        if fd is None:
            self._unselectable.append(link)
        else:
            self.selector.register(fd, selectors.EVENT_READ, link)
            self._fds[label] = fd
        return link

    def _watch_descriptors(self) -> None:
        """Unregister links that went down, register the ones reopened since the last poll."""
        for label, link in self.links.items():
            if link.reopener is not None and label in self._fds:
                try:
                    self.selector.unregister(self._fds.pop(label))
                except (KeyError, ValueError):
                    pass
            elif link.revive() or (label not in self._fds and link not in self._unselectable):
                fd = link.fileno()
                if fd is not None:
                    self.selector.register(fd, selectors.EVENT_READ, link)
                    self._fds[label] = fd

    def poll(self, timeout_s: float) -> list[tuple[Link, Any]]:
        """Wait up to ``timeout_s`` (wall) for frames on any link; return (link, message) pairs."""
        self._watch_descriptors()
        ready: list[Link] = list(self._unselectable)
        if self.selector.get_map():
            wait = 0.0 if ready else max(timeout_s, 0.0)
            ready += [key.data for key, _ in self.selector.select(wait)]
        elif not ready:
            time.sleep(max(timeout_s, 0.0))
        if len(ready) > 1:  # a rotating start: the bound does not always favour the same links
            self._turn += 1
            k = self._turn % len(ready)
            ready = ready[k:] + ready[:k]
        wall = time.time()
        out = []
        hook = self.on_frame
        for link in ready:
            for msg in link.read(wall):
                if hook is not None:
                    hook(bytes(msg.get_msgbuf()), wall, False)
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

    def counters(self) -> dict[str, int]:
        """All links' counters summed, by name, for the status report (frames, refusals by kind)."""
        names = ("frames_in", "frames_out", "bad_frames", "send_errors", "datagrams", "capped_polls", "downs", "reconnects")
        out: dict[str, int] = dict.fromkeys(names, 0)
        for link in self.links.values():
            s = link.stats
            for k in names:
                out[k] += getattr(s, k)
            for k, v in s.hostile.as_dict().items():
                out[k] = out.get(k, 0) + v
            if link.signing_stats is not None:
                sig = link.signing_stats
                for k, v in (("good_signature", sig.good), ("unsigned", sig.unsigned),
                             ("bad_signature", sig.bad_signature), ("replayed", sig.replayed),
                             ("unsigned_allowed", sig.unsigned_allowed)):
                    out[k] = out.get(k, 0) + v
        return out

    def close(self) -> None:
        for link in self.links.values():
            link.close()
        self.selector.close()
