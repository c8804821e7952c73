"""How long to wait for a vehicle's answer: RFC 6298's retransmission timer, per vehicle.

Rules for this module: ``RttEstimator`` is a plain value holder fed by whoever sees a
request and its answer (mission transfers, commands). It never reads a clock: callers
hand it round-trip samples in seconds. One estimator per vehicle is shared by all the
transfers and commands to it, so what one learns paces the next.

The rules (RFC 6298 section 2, with TCP's numbers replaced by a radio link's):

- the first sample R sets SRTT = R, RTTVAR = R / 2; each later one
  RTTVAR = (1 - beta) RTTVAR + beta |SRTT - R|, then SRTT = (1 - alpha) SRTT + alpha R,
  alpha = 1/8, beta = 1/4;
- RTO = SRTT + max(G, K RTTVAR), K = 4, inside [``min_rto_s``, ``max_rto_s``]; before any
  sample RTO is ``initial_rto_s``;
- Karn's rule: a request that was sent more than once gives no sample (its answer cannot
  be told apart from the answer to the resend); the caller keeps to it, ``sample`` trusts it;
- each timeout in a row doubles the RTO (``timed_out``), at most ``max_backoff`` times;
  progress (``progressed``, or any sample) resets the back-off.

Where we part from TCP: TCP's timeouts mean congestion, a jammed link's mean loss, and a
lost frame says nothing about the round trip. So the first ``grace`` timeouts in a row
keep the base RTO, as many as the link's loss explains (``expect_loss``: all of them
failing is less likely than ``GRACE_P``); only past those, when the silence is more than
loss (an outage, or a round trip grown past the RTO), does the back-off double it.
"""
from __future__ import annotations

import math
from dataclasses import dataclass, field

# RFC 6298 section 2: the gains and the variance factor.
ALPHA = 1.0 / 8.0
BETA = 1.0 / 4.0
K = 4.0
# Ours, not TCP's (RFC 6298 2.4 rounds RTO up to 1 s, for delayed ACKs a vehicle does not
# have): a vehicle answers a mission request or a command at once, so a few tens of ms
# above the measured round trip is enough to tell a lost frame from a late one.
MIN_RTO_S = 0.02
GRANULARITY_S = 0.005  # G: the scheduling jitter of a ground station and a vehicle loop
MAX_RTO_S = 3.0  # the slowest link we plan for (a satellite hop and a busy vehicle)
INITIAL_RTO_S = 1.0  # RFC 6298 2.1: before any sample
MAX_BACKOFF = 3  # doublings at most: RTO x 8
GRACE_P = 0.05  # expect_loss: timeouts in a row past which loss alone is this unlikely
GRACE_MAX = 50


@dataclass
class RttEstimator:
    """Smoothed round trip (``srtt_s``), its variation (``rttvar_s``) and the back-off.

    ``min_rto_s``/``max_rto_s``: bounds of the timeout (s). ``granularity_s``: G, the
    smallest variation allowed for (s). ``initial_rto_s``: the timeout before any sample
    (s). ``max_backoff``: how many timeouts in a row may double it.
    """

    min_rto_s: float = MIN_RTO_S
    max_rto_s: float = MAX_RTO_S
    granularity_s: float = GRANULARITY_S
    initial_rto_s: float = INITIAL_RTO_S
    max_backoff: int = MAX_BACKOFF
    # what it has learned (state, not settings)
    grace: int = field(default=0, init=False)
    srtt_s: float | None = field(default=None, init=False)
    rttvar_s: float | None = field(default=None, init=False)
    in_row: int = field(default=0, init=False)  # timeouts in a row since the last progress
    samples: int = field(default=0, init=False)
    timeouts: int = field(default=0, init=False)

    @classmethod
    def seeded(cls, rtt_s: float, **bounds: float) -> RttEstimator:
        """An estimator that has already seen one round trip of ``rtt_s`` (s), e.g. one
        measured on the link before; a non-finite or negative ``rtt_s`` seeds nothing."""
        est = cls(**bounds)  # type: ignore[arg-type]
        est.sample(rtt_s)
        return est

    @property
    def base_rto_s(self) -> float:
        """The timeout without back-off (s): SRTT + max(G, K RTTVAR), clamped."""
        if self.srtt_s is None or self.rttvar_s is None:
            raw = self.initial_rto_s
        else:
            raw = self.srtt_s + max(self.granularity_s, K * self.rttvar_s)
        return min(max(raw, self.min_rto_s), self.max_rto_s)

    @property
    def backoff(self) -> int:
        """Doublings in force: timeouts in a row past ``grace``, at most ``max_backoff``."""
        return min(max(self.in_row - self.grace, 0), self.max_backoff)

    @property
    def rto_s(self) -> float:
        """The timeout to arm now (s): the base one doubled ``backoff`` times."""
        return min(self.base_rto_s * 2.0 ** self.backoff, self.max_rto_s)

    def expect_loss(self, loss: float) -> None:
        """The link loses ``loss`` of the frames each way: a round trip fails with
        f = 1 - (1 - loss)^2, so ``grace`` = the timeouts in a row with f^grace >= GRACE_P."""
        p = min(max(loss if math.isfinite(loss) else 0.0, 0.0), 0.99)
        fail = 1.0 - (1.0 - p) ** 2
        self.grace = 0 if fail <= 0 else min(math.ceil(math.log(GRACE_P) / math.log(fail)), GRACE_MAX)

    @property
    def duplicate_window_s(self) -> float:
        """How soon after an answer (s) a repeat of the request it answered cannot be a
        reaction to it: the vehicle sent that repeat before the answer could reach it.
        SRTT plus one deviation; 0 before any sample (every repeat is taken as real)."""
        if self.srtt_s is None or self.rttvar_s is None:
            return 0.0
        return self.srtt_s + self.rttvar_s

    def sample(self, rtt_s: float) -> None:
        """One round trip (s) of a request sent once (Karn's rule); resets the back-off."""
        if not math.isfinite(rtt_s) or rtt_s < 0:
            return
        if self.srtt_s is None or self.rttvar_s is None:
            self.srtt_s, self.rttvar_s = rtt_s, rtt_s / 2.0
        else:
            self.rttvar_s = (1.0 - BETA) * self.rttvar_s + BETA * abs(self.srtt_s - rtt_s)
            self.srtt_s = (1.0 - ALPHA) * self.srtt_s + ALPHA * rtt_s
        self.samples += 1
        self.in_row = 0

    def timed_out(self) -> None:
        """A timer of this RTO expired without an answer: one more in a row."""
        self.timeouts += 1
        self.in_row += 1

    def progressed(self) -> None:
        """The vehicle answered (even a resent request, which gives no sample): the
        link carries frames again, so the back-off starts over."""
        self.in_row = 0
