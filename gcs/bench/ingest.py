"""Telemetry ingest: how many MAVLink messages a second the GCS's receive path takes in.

A sender process (``gcs.bench.sender``) replays pre-encoded telemetry of 250 system ids
at 4x the stub's rates (35,000 frames/s: the traffic of 1,000 vehicles at 10 Hz
position with their other streams) over real UDP on 127.0.0.1. Receivers, each in this
process, one after another on the same frames:

- ``gcs``: the GCS's own path: ``gcs.edge.link.Links.poll`` (pymavlink ``recv_msg`` through
  one selector, the .tlog hook) and ``gcs.fleet.swarm.Swarm.handle`` (routing by sysid and the
  per-vehicle state update of ``gcs.fleet.vehicle.Vehicle``);
- ``pymavlink``: the baseline, bare pymavlink on the same socket path (a
  ``mavutil.mavlink_connection("udpin:...")`` and ``recv_msg`` until it is dry);
- ``parse_buffer``: pymavlink's parser alone on the same bytes in memory
  (``MAVLink.parse_buffer`` per datagram), the ceiling of anything built on it.

``blast`` sends flat out: the receiver is never idle, so messages per second of its
wall time while busy is its capacity (the kernel drops what it cannot take). ``paced``
sends on the real timetable: the share received and the receiver's CPU use say whether
the GCS keeps up with 1,000 vehicles in real time on one core.
"""
from __future__ import annotations

import os
import selectors
import struct
import subprocess
import sys
import tempfile
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

from gcs.edge.link import Links
from gcs.fleet.swarm import Swarm
from models.world.geo import Home

ROOT = Path(__file__).resolve().parents[2]
IDLE_S = 0.4  # a receiver stops after this long without a frame (wall s)
SENDER_START_S = 60.0


class Sender:
    """The sender process: started, told what to send, stopped by its pid."""

    def __init__(self, vehicles: int, seconds: float, rate_scale: float) -> None:
        env = dict(os.environ, PYTHONPATH=str(ROOT) + os.pathsep + os.environ.get("PYTHONPATH", ""))
        self.proc = subprocess.Popen(
            [sys.executable, "-m", "gcs.bench.sender", "--vehicles", str(vehicles), "--seconds", str(seconds),
             "--rate-scale", str(rate_scale)], cwd=ROOT, env=env, stdin=subprocess.PIPE, stdout=subprocess.PIPE,
            text=True, start_new_session=True)
        head = self._line(SENDER_START_S).split()
        if not head or head[0] != "ready":
            self.close()
            raise RuntimeError(f"the sender did not start: {head}")
        self.frames, self.bytes = int(head[1]), int(head[2])

    def _line(self, timeout_s: float) -> str:
        sel = selectors.DefaultSelector()
        sel.register(self.proc.stdout, selectors.EVENT_READ)  # type: ignore[arg-type]
        ok = sel.select(timeout_s)
        sel.close()
        return self.proc.stdout.readline() if ok else ""  # type: ignore[union-attr]

    def start(self, cmd: str) -> None:
        self.proc.stdin.write(cmd + "\n")  # type: ignore[union-attr]
        self.proc.stdin.flush()  # type: ignore[union-attr]

    def wait_done(self, timeout_s: float = 60.0) -> tuple[int, float]:
        parts = self._line(timeout_s).split()
        return (int(parts[1]), float(parts[2])) if parts and parts[0] == "done" else (0, 0.0)

    def close(self) -> None:
        if self.proc.poll() is None:
            try:
                self.start("quit")
                self.proc.wait(5)
            except (OSError, subprocess.TimeoutExpired):
                self.proc.kill()
                self.proc.wait(5)


def _receive(poll: Callable[[], int], wait: Callable[[float], bool], deadline_s: float,
             idle_s: float = IDLE_S) -> dict[str, float]:
    """Drain until idle for ``idle_s``: messages, wall seconds from the first to the last, CPU seconds used."""
    count, first, last, cpu0 = 0, None, None, time.thread_time()
    end = time.monotonic() + deadline_s
    while time.monotonic() < end:
        if not wait(idle_s if first is not None else 5.0):
            break
        # time each poll from its start: one poll may drain a whole blast on an idle machine
        # (bare recv_msg reads until the socket is dry), which a poll-end stamp would call 0 s
        began = time.perf_counter()
        got = poll()
        if got:
            first = began if first is None else first
            last, count = time.perf_counter(), count + got
    wall = (last - first) if first is not None and last is not None else 0.0
    return {"msgs": count, "wall_s": wall, "cpu_s": time.thread_time() - cpu0}


def gcs_receiver(rcvbuf: int | None = None) -> tuple[int, Callable[[], int], Callable[[float], bool], Callable[[], Any]]:
    """The GCS path on a udpin link: (port, poll, wait, close). ``rcvbuf``: a socket
    receive buffer (bytes) to try instead of the OS default (not what gcs.edge.link does today)."""
    links = Links(on_frame=lambda raw, wall, out: None)  # the service always sets the .tlog hook
    link = links.open("bench", "udpin:127.0.0.1:0")
    if rcvbuf is not None:
        import socket

        link.conn.port.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, rcvbuf)
    swarm = Swarm(Home(36.3725, 127.3604, 0.0))
    sel = selectors.DefaultSelector()
    sel.register(link.fileno(), selectors.EVENT_READ)

    def poll() -> int:
        out = links.poll(0.0)
        now = time.monotonic()
        for lk, msg in out:
            swarm.handle(msg, lk.label, now)
        return len(out)

    def close() -> None:
        sel.close()
        links.close()
        return len(swarm.vehicles)

    return link.conn.port.getsockname()[1], poll, lambda t: bool(sel.select(t)), close


def bare_receiver() -> tuple[int, Callable[[], int], Callable[[float], bool], Callable[[], Any]]:
    """Bare pymavlink on a udpin socket: recv_msg until it returns None."""
    from pymavlink import mavutil

    conn = mavutil.mavlink_connection("udpin:127.0.0.1:0", dialect="ardupilotmega")
    sel = selectors.DefaultSelector()
    sel.register(conn.fd, selectors.EVENT_READ)

    def poll() -> int:
        n = 0
        while conn.recv_msg() is not None:
            n += 1
        return n

    def close() -> None:
        sel.close()
        conn.close()

    return conn.port.getsockname()[1], poll, lambda t: bool(sel.select(t)), close


def parse_buffer_rate(dump_file: Path, robust: bool = False) -> tuple[float, float]:
    """pymavlink's parser alone on the same frames in memory: messages per wall and per CPU second."""
    from pymavlink.dialects.v20 import ardupilotmega as m

    data = dump_file.read_bytes()
    grams, i = [], 0
    while i < len(data):
        (n,) = struct.unpack_from("<H", data, i)
        grams.append(data[i + 2 : i + 2 + n])
        i += 2 + n
    mav = m.MAVLink(None)
    mav.robust_parsing = robust
    t0, c0, count = time.perf_counter(), time.thread_time(), 0
    for g in grams:
        count += len(mav.parse_buffer(g) or ())
    return count / (time.perf_counter() - t0), count / max(time.thread_time() - c0, 1e-9)


def _rate(r: dict[str, float]) -> float:
    return r["msgs"] / r["wall_s"] if r["wall_s"] > 0 else 0.0


def run_ingest(seconds: float, rounds: int, say: Callable[[str], None] = lambda s: None,
               idle_s: float = IDLE_S) -> dict[str, Any]:
    """Blast rounds for each receiver (alternating, best round each), one paced round for the GCS;
    a receiver stops after ``idle_s`` wall seconds without a frame."""
    sender = Sender(250, seconds, 4.0)
    try:
        say(f"ingest: sender ready, {sender.frames} frames ({sender.bytes} bytes) per round")
        best = {"gcs": 0.0, "pymavlink": 0.0}
        cpu_rate = {"gcs": 0.0, "pymavlink": 0.0}
        for k in range(rounds):
            for name, make in (("gcs", gcs_receiver), ("pymavlink", bare_receiver)):
                port, poll, wait, close = make()
                sender.start(f"blast 127.0.0.1 {port}")
                r = _receive(poll, wait, 60.0, idle_s)
                sent, _ = sender.wait_done()
                close()
                best[name] = max(best[name], _rate(r))
                cpu_rate[name] = max(cpu_rate[name], r["msgs"] / r["cpu_s"] if r["cpu_s"] > 0 else 0.0)
                say(f"ingest round {k + 1}/{rounds} {name}: {_rate(r):,.0f} msg/s ({r['msgs']}/{sent} received)")
        with tempfile.TemporaryDirectory() as tmp:
            dump = Path(tmp) / "frames.bin"
            sender.start(f"dump {dump}")
            sender.wait_done()
            parse = max(parse_buffer_rate(dump) for _ in range(2))
            parse_robust = parse_buffer_rate(dump, robust=True)
        paced = {}
        for label, buf in (("default", None), ("rcvbuf_4mb", 4 << 20)):
            port, poll, wait, close = gcs_receiver(buf)
            sender.start(f"paced 127.0.0.1 {port}")
            r = _receive(poll, wait, seconds + 30.0, idle_s)
            sent, sent_wall = sender.wait_done()
            paced[label] = {"received_share": round(r["msgs"] / sent, 4) if sent else 0.0,
                            "cpu_share": round(r["cpu_s"] / sent_wall, 3) if sent_wall else 0.0, "vehicles_seen": close()}
            say(f"ingest paced ({label} receive buffer): {r['msgs']}/{sent} received in {sent_wall:.1f} s, "
                f"CPU {r['cpu_s']:.2f} s")
    finally:
        sender.close()
    return {
        "gcs_msgs_per_s": round(best["gcs"]), "pymavlink_msgs_per_s": round(best["pymavlink"]),
        "ratio": round(best["gcs"] / best["pymavlink"], 3) if best["pymavlink"] else 0.0,
        "gcs_msgs_per_cpu_s": round(cpu_rate["gcs"]), "pymavlink_msgs_per_cpu_s": round(cpu_rate["pymavlink"]),
        "ratio_cpu": round(cpu_rate["gcs"] / cpu_rate["pymavlink"], 3) if cpu_rate["pymavlink"] else 0.0,
        "parse_buffer_msgs_per_s": round(parse[0]), "parse_buffer_msgs_per_cpu_s": round(parse[1]),
        "parse_buffer_robust_msgs_per_cpu_s": round(parse_robust[1]),
        "offered_msgs_per_s": round(sender.frames / seconds), "paced": paced, "frames_per_round": sender.frames,
    }
