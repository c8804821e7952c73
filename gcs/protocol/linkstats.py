"""Packet loss estimated from MAVLink sequence numbers.

Rules for this module: pure bookkeeping, no clock. Every MAVLink frame carries an 8-bit
sequence number that its sender increments per frame; gaps are lost frames. The GCS
falls back on this loss share to estimate a vehicle's disruption P when the vehicle
does not report one (the paper's P is the share of packets a link loses).

Limits: a gap of more than ``256 - REORDER_SPAN`` frames in a row cannot be told from
reordering (the counter is only 8 bits), and a link that has gone wholly silent shows
no gaps at all: pair this with heartbeat supervision.
"""
from __future__ import annotations

from bisect import insort
from collections import deque
from typing import Any

from gcs.protocol.mission_types import src_of

SEQ_MODULO = 256  # MAVLink's seq is a uint8
# A frame up to this many behind the newest is a late (reordered) frame or a duplicate;
# further behind it is read as a jump forward past lost frames.
REORDER_SPAN = 32
DEFAULT_WINDOW = 200  # frames (of the sender's sequence) the estimate spans


class SequenceLossCounter:
    """Loss share over the last ``window`` sequence numbers of one sender.

    Tolerates 8-bit wraparound, duplicates (counted, not received twice) and frames
    arriving out of order (a late frame fills its gap).
    """

    def __init__(self, window: int = DEFAULT_WINDOW) -> None:
        if window < 2:
            raise ValueError("window must be at least 2 frames")
        self.window = window
        self.duplicates = 0
        self.reordered = 0
        self.received_total = 0
        self._first: int | None = None  # unwrapped seq of the first frame
        self._newest = 0  # unwrapped seq of the newest frame
        self._seen: deque[int] = deque()  # unwrapped seqs received, ascending
        self._seen_set: set[int] = set()

    def observe(self, seq: int) -> None:
        """Note a received frame's sequence number (0..255)."""
        seq &= 0xFF
        if self._first is None:
            self._first = self._newest = seq
            self._add(seq)
            return
        ahead = (seq - self._newest) % SEQ_MODULO
        if ahead == 0:
            self.duplicates += 1
        elif ahead < SEQ_MODULO - REORDER_SPAN:
            self._newest += ahead
            self._add(self._newest)
            self._trim()
        else:
            self._late(self._newest - (SEQ_MODULO - ahead))

    def _late(self, unwrapped: int) -> None:
        if unwrapped in self._seen_set:
            self.duplicates += 1
        elif unwrapped >= self._window_start and unwrapped >= (self._first or 0):
            self.reordered += 1
            insort(self._seen, unwrapped)
            self._seen_set.add(unwrapped)
            self.received_total += 1

    def _add(self, unwrapped: int) -> None:
        self._seen.append(unwrapped)
        self._seen_set.add(unwrapped)
        self.received_total += 1

    @property
    def _window_start(self) -> int:
        return max(self._newest - self.window + 1, self._first or 0)

    def _trim(self) -> None:
        start = self._window_start
        while self._seen and self._seen[0] < start:
            self._seen_set.discard(self._seen.popleft())

    @property
    def expected(self) -> int:
        """Frames the sender sent within the window (received or not)."""
        return 0 if self._first is None else self._newest - self._window_start + 1

    @property
    def span(self) -> int:
        """Frames the sender sent since the first one heard (received or not), across wraps."""
        return 0 if self._first is None else self._newest - self._first + 1

    @property
    def received(self) -> int:
        """Frames received within the window (duplicates not counted)."""
        return len(self._seen)

    @property
    def loss(self) -> float | None:
        """Share of the window's frames that were lost, or None before two frames."""
        n = self.expected
        if n < 2:
            return None
        return max(0.0, 1.0 - self.received / n)


class SequenceLossTable:
    """One ``SequenceLossCounter`` per sender (system id, component id)."""

    def __init__(self, window: int = DEFAULT_WINDOW) -> None:
        self.window = window
        self.counters: dict[tuple[int, int], SequenceLossCounter] = {}

    def handle_message(self, msg: Any) -> None:
        """Note a decoded message's header sequence number under its sender."""
        key = src_of(msg)
        counter = self.counters.get(key)
        if counter is None:
            counter = self.counters[key] = SequenceLossCounter(self.window)
        counter.observe(int(msg.get_seq()))

    def loss(self, sysid: int, compid: int = 1) -> float | None:
        """Loss share of that sender's frames, or None if not enough were heard."""
        counter = self.counters.get((sysid, compid))
        return counter.loss if counter is not None else None
