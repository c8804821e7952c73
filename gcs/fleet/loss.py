"""A vehicle's link loss by window of vehicle time, from MAVLink sequence gaps, sans-IO.

With no ``JAM_P`` (real autopilots send none) the share of frames a vehicle's link loses
is the GCS's only measure of its disruption P (the paper's P is that share). The 200-frame
counter of ``gcs.protocol.linkstats`` spans about ten vehicle seconds at the streams the GCS
asks for: a mean over 50-100 m of flight at 5-10 m/s, far too late for a loss curve that
climbs from 1 % to 50 % within 20 m. ``LossWindows`` cuts the same sequence counts into
``BUCKET_S`` buckets of vehicle time, so that

- the P the estimator gets is the share over the newest ``RECENT_S`` (about 20-50 frames),
  and ``window_packets`` says exactly how many frames that share was counted over (the
  binomial likelihood of the estimator needs the count, not a guess);
- ``trend()`` gives the caution (``gcs.control.caution``) the newest ``RISE_S``, the
  ``BEFORE_S`` before it and the far-field baseline (the rest of the last ``KEEP_S``).

Fed with the sequence counter's running totals (``span``: frames sent since the first heard,
``received_total``) at each position report; a frame that arrives late fills its gap in the
bucket it arrives in. Vehicle time going back (a restart) starts it afresh.
"""
from __future__ import annotations

from collections import deque

from gcs.control.decision import LossTrend

BUCKET_S = 0.5  # vehicle s per bucket
RECENT_S = 2.0  # the newest window: the P the estimator gets
RISE_S = 2.0  # the caution's "now" (1 s windows hold ~20 frames: a 3x rise is within their noise)
BEFORE_S = 4.0  # the window before it, which a rise is measured against
KEEP_S = 60.0  # buckets kept; those older than RECENT_S + BEFORE_S are the far-field baseline


class LossWindows:
    """Frames sent and lost per bucket of vehicle time (module doc)."""

    def __init__(self) -> None:
        self.buckets: deque[tuple[int, int]] = deque(maxlen=int(KEEP_S / BUCKET_S))  # (lost, sent)
        self._mark: tuple[float, int, int] | None = None  # bucket start: (t, span, received)

    def observe(self, t_s: float, span: int, received: int) -> None:
        """The sequence counter's totals at vehicle time ``t_s``."""
        m = self._mark
        if m is None or t_s < m[0] or span < m[1]:
            self.buckets.clear()
            self._mark = (t_s, span, received)
            return
        if t_s - m[0] < BUCKET_S:
            return
        sent = span - m[1]
        lost = min(max(sent - (received - m[2]), 0), sent)
        self.buckets.append((lost, sent))
        self._mark = (t_s, span, received)

    def pooled(self, seconds: float, skip_s: float = 0.0) -> tuple[int, int]:
        """(lost, sent) over the ``seconds`` of buckets before the newest ``skip_s``."""
        k, skip = int(round(seconds / BUCKET_S)), int(round(skip_s / BUCKET_S))
        b = list(self.buckets)
        part = b[max(len(b) - skip - k, 0):max(len(b) - skip, 0)]
        return sum(x[0] for x in part), sum(x[1] for x in part)

    @property
    def ready(self) -> bool:
        """A whole recent window has been counted."""
        return len(self.buckets) >= int(round(RECENT_S / BUCKET_S))

    def recent(self) -> tuple[int, int]:
        return self.pooled(RECENT_S)

    def trend(self) -> LossTrend:
        return LossTrend(self.pooled(RISE_S), self.pooled(BEFORE_S, RISE_S), self.pooled(KEEP_S, RISE_S + BEFORE_S))
