"""The telemetry log: every MAVLink frame the GCS sends and receives, as a ``.tlog``.

Format (what MAVProxy, QGroundControl and MAVExplorer read): a sequence of records,
each an 8-byte big-endian count of microseconds since the Unix epoch followed by the
raw MAVLink frame. The stamps run in *vehicle* time (``VehicleClock``): the first
record is stamped with the wall time it arrived, every later one that plus the
vehicle seconds flown since, so a flight against a stub at ``--speed 10`` replays at
flight speed, not ten times fast. A log already at the path is kept (renamed
``<name>.1.tlog``, ``.2``, ...): a GCS restarted after a crash never truncates it.

The GCS's own jammer estimate is written into the same log as MAVLink frames from
system 255 (the GCS), component 190, so ``antijam plot`` recovers it afterwards (see
docs/MAVLINK.md, "The estimate in the .tlog"):

- ``NAMED_VALUE_INT`` ``EST_N``: number of jammers in the estimate (sent first),
  ``EST_INF``: 1 if the estimate is informative, else 0; ``time_boot_ms`` = vehicle ms.
- per jammer ``i`` (most confident first, at most ``MAX_JAMMERS``): ``DEBUG_VECT``
  ``EST<i>`` x, y = local east/north (m), z = r_tau (m); ``DEBUG_VECT`` ``EST<i>S``
  x = position 1-sigma (m), y = r_tau 1-sigma (m), z = strength A; ``time_usec`` =
  vehicle microseconds.
- ``STATUSTEXT`` "plan <reason> sysid <n>: <k> wp" at each plan's vehicle time, and
  "target <x> <y>" (local m) whenever the formation target is new (a ``set-target``).

The control thread only appends to a bounded deque; a background thread encodes,
writes and flushes periodically.
"""
from __future__ import annotations

import struct
import sys
import threading
import time
from collections import deque
from pathlib import Path
from typing import Any, BinaryIO

from pymavlink.dialects.v20 import common as mavlink2

from gcs.edge.sink import PlanReport, StatusReport, VehicleReport
from models.estimator.snapshot import Estimate

GCS_SYSID = 255
GCS_COMPID = 190  # MAV_COMP_ID_MISSIONPLANNER
MAX_JAMMERS = 10  # "EST9S" is the longest name that fits DEBUG_VECT's char[10]
_STAMP = struct.Struct(">Q")
_V2_MAGIC, _V1_MAGIC = 0xFD, 0xFE
_V2_SIGNED = 0x01  # incompat_flags bit: 13-byte signature follows the checksum
# Messages whose payload starts with uint32 time_boot_ms (common.xml): ATTITUDE,
# LOCAL_POSITION_NED, GLOBAL_POSITION_INT.
_TIME_BOOT_MSGS = frozenset({30, 32, 33})
# A vehicle clock step forward larger than this (s), beyond what the wall time since the
# last step allows at this rate, is not taken (one spoofed far-future frame must not
# push every later stamp years ahead).
_MAX_STEP_S = 5.0
_MAX_RATE = 100.0


class TlogError(OSError):
    """The log file cannot be opened; one line."""


def split_frames(raw: bytes) -> list[bytes]:
    """Cut a datagram that may hold several MAVLink 1/2 frames into frames.

    Bytes that do not start a frame (or a truncated tail) are kept as one chunk, so
    nothing received is lost from the log.
    """
    out: list[bytes] = []
    i = 0
    while i < len(raw):
        magic = raw[i]
        if magic == _V2_MAGIC and i + 3 <= len(raw):
            n = 12 + raw[i + 1] + (13 if raw[i + 2] & _V2_SIGNED else 0)
        elif magic == _V1_MAGIC and i + 2 <= len(raw):
            n = 8 + raw[i + 1]
        else:
            n = len(raw) - i
        n = min(n, len(raw) - i)
        out.append(raw[i:i + n])
        i += n
    return out


def time_boot_s(frame: bytes) -> float | None:
    """The vehicle time (s) a received frame carries, or None (no time_boot_ms in it)."""
    if len(frame) >= 10 and frame[0] == _V2_MAGIC:
        msgid, start = frame[7] | frame[8] << 8 | frame[9] << 16, 10
    elif len(frame) >= 6 and frame[0] == _V1_MAGIC:
        msgid, start = frame[5], 6
    else:
        return None
    if msgid not in _TIME_BOOT_MSGS:
        return None
    head = frame[start:start + min(frame[1], 4)].ljust(4, b"\0")  # MAVLink 2 trims trailing zeros
    return struct.unpack("<I", head)[0] / 1000.0


class VehicleClock:
    """Record stamps in vehicle time: the first record's wall time, plus vehicle seconds since.

    The vehicle time is the newest ``time_boot_ms`` heard (as the GCS's own clock,
    DESIGN "Time"); a forward step the wall clock cannot explain is left out."""

    def __init__(self) -> None:
        self.base_us: int | None = None
        self.first_s: float | None = None
        self.now_s: float | None = None
        self._wall_at = 0.0

    def observe(self, t_s: float, wall: float) -> None:
        """A vehicle time heard at wall time ``wall``."""
        if self.now_s is None:
            self.first_s = self.now_s = t_s
        elif t_s > self.now_s:
            if t_s - self.now_s > _MAX_STEP_S + _MAX_RATE * max(wall - self._wall_at, 0.0):
                return
            self.now_s = t_s
        else:
            return
        self._wall_at = wall

    def stamp_us(self, wall: float, t_s: float | None = None) -> int:
        """The stamp of a record arriving at ``wall`` (for vehicle time ``t_s`` when it has one)."""
        if self.base_us is None:
            self.base_us = max(int(wall * 1e6), 0)
        if self.first_s is None or self.now_s is None:
            return self.base_us
        t = self.now_s if t_s is None else min(max(t_s, self.first_s), self.now_s)
        return self.base_us + int(round((t - self.first_s) * 1e6))


def keep_old_log(path: Path) -> Path | None:
    """Move a log already at ``path`` to the first free ``<stem>.<n><suffix>``; return it."""
    if not path.exists() or path.stat().st_size == 0:
        return None
    n = 1
    while (old := path.with_name(f"{path.stem}.{n}{path.suffix}")).exists():
        n += 1
    path.rename(old)
    return old


def estimate_frames(t: float, estimate: Estimate, mav: mavlink2.MAVLink) -> list[bytes]:
    """The GCS's estimate at vehicle time ``t`` (s) as MAVLink 2 frames from sysid 255."""
    ms = max(int(round(t * 1000.0)), 0) & 0xFFFFFFFF
    us = max(int(round(t * 1e6)), 0)
    jammers = estimate.jammers[:MAX_JAMMERS]
    msgs: list[Any] = [
        mav.named_value_int_encode(ms, b"EST_N", len(jammers)),
        mav.named_value_int_encode(ms, b"EST_INF", 1 if estimate.informative else 0),
    ]
    for i, j in enumerate(jammers):
        msgs.append(mav.debug_vect_encode(f"EST{i}".encode(), us, j.x, j.y, j.r_tau_m))
        msgs.append(mav.debug_vect_encode(f"EST{i}S".encode(), us, _f32(j.pos_std_m), _f32(j.r_tau_std_m), j.A))
    return [bytes(m.pack(mav)) for m in msgs]


def _f32(v: float) -> float:
    """Clamp to what a float32 holds (an unbounded std is written as 3e38)."""
    return max(min(float(v), 3.0e38), -3.0e38) if v == v else 3.0e38


class TlogSink:
    """Records MAVLink frames (and the GCS's estimates) to one ``.tlog`` without blocking."""

    def __init__(self, path: str | Path, flush_s: float = 0.5, max_pending: int = 200_000) -> None:
        self.path = Path(path)
        if not self.path.parent.is_dir():  # a typo in a path must not make folders
            raise TlogError(f"{self.path}: cannot write the telemetry log: folder {self.path.parent} does not exist")
        try:
            self.kept = keep_old_log(self.path)
            self._file: BinaryIO = open(self.path, "xb")
        except OSError as e:
            raise TlogError(f"{self.path}: cannot write the telemetry log: {e.strerror}") from None
        self.clock = VehicleClock()
        self._target: tuple[float, float] | None = None
        self._flush_s = flush_s
        self._max_pending = max_pending
        self._pending: deque[tuple[str, float, Any]] = deque()
        self._mav = mavlink2.MAVLink(None, srcSystem=GCS_SYSID, srcComponent=GCS_COMPID)
        self.frames_written = 0
        self.dropped = 0
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._run, name="tlog-writer", daemon=True)
        self._thread.start()

    def _push(self, item: tuple[str, float, Any]) -> None:
        if len(self._pending) >= self._max_pending:
            self.dropped += 1  # the writer cannot keep up (disk stalled): drop, never block
            return
        self._pending.append(item)

    def on_mavlink(self, raw: bytes, wall_time: float, outgoing: bool) -> None:
        self._push(("frame", wall_time, bytes(raw)))

    def on_estimate(self, t: float, estimate: Estimate) -> None:
        self._push(("estimate", time.time(), (t, estimate)))  # stamped at vehicle time t

    def on_telemetry(self, report: VehicleReport) -> None:
        """The vehicles' own frames are already in the log."""

    def on_plan(self, plan: PlanReport) -> None:
        """A STATUSTEXT from the GCS at the plan's vehicle time (the upload frames follow):
        a replay shows when and why each vehicle was given a path."""
        text = f"plan {plan.reason} sysid {plan.sysid}: {len(plan.waypoints)} wp"
        self._push(("text", time.time(), (plan.t, text)))

    def on_status(self, status: StatusReport) -> None:
        """A STATUSTEXT "target <x> <y>" (local m) when the formation target is new (``antijam plot``)."""
        if status.target is not None and status.target != self._target:
            self._target = status.target
            self._push(("text", time.time(), (status.t, f"target {status.target[0]:.1f} {status.target[1]:.1f}")))

    def _run(self) -> None:
        while not self._stop.wait(self._flush_s):
            self._drain()
        self._drain()

    def _drain(self) -> None:
        chunks: list[bytes] = []
        while self._pending:
            kind, wall_time, value = self._pending.popleft()
            if kind == "frame":
                for frame in split_frames(value):
                    t = time_boot_s(frame)
                    if t is not None:
                        self.clock.observe(t, wall_time)
                    chunks.append(_STAMP.pack(self.clock.stamp_us(wall_time)) + frame)
            else:
                stamp = _STAMP.pack(self.clock.stamp_us(wall_time, value[0]))
                frames = self._encode_estimate(*value) if kind == "estimate" else [self._text_frame(value[1])]
                chunks.extend(stamp + frame for frame in frames)
        if not chunks:
            return
        try:
            self._file.write(b"".join(chunks))
            self._file.flush()
            self.frames_written += len(chunks)
        except OSError as e:
            self.dropped += len(chunks)
            print(f"antijam tlog: {self.path}: write failed: {e.strerror}", file=sys.stderr)

    def _encode_estimate(self, t: float, estimate: Estimate) -> list[bytes]:
        try:
            return estimate_frames(t, estimate, self._mav)
        except (ValueError, TypeError, struct.error) as e:
            print(f"antijam tlog: estimate at t={t}: cannot encode: {e}", file=sys.stderr)
            return []

    def _text_frame(self, text: str) -> bytes:
        msg = self._mav.statustext_encode(mavlink2.MAV_SEVERITY_INFO, text.encode()[:50])
        return bytes(msg.pack(self._mav))

    def close(self) -> None:
        """Write everything pending and close the file."""
        if self._stop.is_set():
            return
        self._stop.set()
        self._thread.join(timeout=10.0)
        self._file.close()

    def __enter__(self) -> "TlogSink":
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()
