"""What a GCS-side mission transfer is: what it is told (timeouts), what it tells (events),
and the machine every transfer shares (``Transfer``: addressing, the retry timer, events).

Rules for this module: frozen values and the sans-IO base machine; the four transfers
built on it (upload, download, clear, set current) are in ``mission_client``.
"""
from __future__ import annotations

import math
from collections import Counter
from collections.abc import Hashable
from dataclasses import dataclass, field
from typing import Any

from gcs.protocol.mission_server import REREQUEST_S, UPLOAD_CANCEL_S
from gcs.protocol.rtt import RttEstimator
from gcs.protocol.mission_types import (
    MAV_COMP_ID_ALL,
    MAV_MISSION_TYPE_MISSION,
    MissionItem,
    addressed_to,
    mission_ack,
    mission_type_of,
    src_of,
)

# mavlink.io mission protocol ("Timeouts and retries"): a message that expects an answer
# is resent when its timeout expires; 1500 ms by default, 250 ms for mission items,
# about 5 retries. from_link() stays inside 250-1500 ms.
ITEM_TIMEOUT_MIN_S = 0.25
ITEM_TIMEOUT_MAX_S = 1.5
DEFAULT_RETRIES = 5
MAX_RETRIES_CAP = 20  # our bound, so a dead link fails within seconds, not minutes
# A paced transfer (``TransferTimeouts.paced``) gives up only after this long (s) without
# progress as well: the longest a vehicle itself waits in an upload (ArduPilot's 8 s
# upload_timeout_ms; PX4's is 5 s), so a jammed link is ridden out as long as the vehicle would.
PACED_PATIENCE_S = UPLOAD_CANCEL_S
DEFAULT_RESTARTS = 3
MAX_RESTARTS_CAP = 20
# from_link() sizes retries and restarts so that all of them failing is this unlikely.
TARGET_FAILURE_P = 1e-3


def _attempts_for(fail_p: float, floor: int, cap: int) -> int:
    """Tries after the first so that all of them failing (each with ``fail_p``) is
    below ``TARGET_FAILURE_P``, inside [floor, cap]."""
    if fail_p <= 0.0:
        return floor
    if fail_p >= 1.0:
        return cap
    needed = math.ceil(math.log(TARGET_FAILURE_P) / math.log(fail_p)) - 1
    return min(max(needed, floor), cap)


@dataclass(frozen=True)
class TransferTimeouts:
    """How patient a transfer is.

    ``item_timeout_s``: time (s) to wait for the vehicle's answer before resending (the
    COUNT, the item last sent, a request of a download, ...).
    ``max_retries``: resends in a row without progress before the transfer fails (an
    upload waiting on items also waits out ``vehicle_cancel_s``, see below).
    ``vehicle_rerequest_s``: time (s) the vehicle takes to re-request a lost item on its
    own during an upload (ArduPilot: 1 s); informative, the GCS does not wait for it.
    ``vehicle_cancel_s``: time (s) without an item after which the vehicle gives an
    upload up (ArduPilot: 8 s); while items are outstanding the GCS is at least as patient.
    ``max_restarts``: new MISSION_COUNTs an upload may send after the vehicle left it
    (MAV_MISSION_ERROR / OPERATION_CANCELLED, or silence after the last item).
    ``max_duration_s``: hard limit (s) on the whole transfer.
    ``rtt``: the vehicle's round-trip estimator (``gcs.protocol.rtt``); when given, the
    wait before a resend is its RTO (backed off on timeouts in a row) instead of
    ``item_timeout_s``, and every unambiguous request/answer pair feeds it a sample.
    ``patience_s``: time (s) without progress the transfer also waits out before
    ``max_retries`` ends it (0: the retries alone decide).
    """

    item_timeout_s: float = ITEM_TIMEOUT_MAX_S
    max_retries: int = DEFAULT_RETRIES
    vehicle_rerequest_s: float = REREQUEST_S
    vehicle_cancel_s: float = UPLOAD_CANCEL_S
    max_restarts: int = DEFAULT_RESTARTS
    max_duration_s: float = 120.0
    rtt: RttEstimator | None = field(default=None, compare=False)
    patience_s: float = 0.0

    @classmethod
    def paced(cls, rtt: RttEstimator, loss: float, max_duration_s: float = 120.0) -> TransferTimeouts:
        """Timeouts paced by the vehicle's estimator ``rtt`` (shared with its other
        transfers and commands) on a link losing ``loss`` of the frames each way.

        Resends come one RTO apart; the transfer gives up after ``max_retries`` of them in
        a row (sized from ``loss`` as in ``from_link``) *and* ``PACED_PATIENCE_S`` without
        progress, so a short RTO never makes it give up sooner than the vehicle would.
        Tells ``rtt`` the loss, so that its back-off waits out what the loss explains.
        """
        rtt.expect_loss(loss)
        base = cls.from_link(rtt.srtt_s if rtt.srtt_s is not None else ITEM_TIMEOUT_MAX_S, loss)
        return cls(item_timeout_s=rtt.rto_s, max_retries=base.max_retries, max_restarts=base.max_restarts,
                   max_duration_s=max_duration_s, rtt=rtt, patience_s=PACED_PATIENCE_S)

    @classmethod
    def from_link(cls, rtt_s: float, loss: float) -> TransferTimeouts:
        """Timeouts sized from a measured round-trip time (s) and one-way loss share.

        The item timeout is three round trips plus 50 ms, inside the spec's range; the
        retries make all of them failing less likely than ``TARGET_FAILURE_P`` (a round
        trip fails with 1 - (1 - loss)^2), and so do the restarts (an upload restarts
        when the vehicle's one final ACK is lost, with ``loss``).
        """
        rtt = rtt_s if math.isfinite(rtt_s) and rtt_s >= 0 else ITEM_TIMEOUT_MAX_S
        p = min(max(loss if math.isfinite(loss) else 1.0, 0.0), 1.0)
        timeout = min(max(3.0 * rtt + 0.05, ITEM_TIMEOUT_MIN_S), ITEM_TIMEOUT_MAX_S)
        retries = _attempts_for(1.0 - (1.0 - p) ** 2, DEFAULT_RETRIES, MAX_RETRIES_CAP)
        restarts = _attempts_for(p, DEFAULT_RESTARTS, MAX_RESTARTS_CAP)
        return cls(item_timeout_s=timeout, max_retries=retries, max_restarts=restarts)


# --- events


@dataclass(frozen=True)
class UploadCompleted:
    """The vehicle acknowledged the whole mission with MAV_MISSION_ACCEPTED."""

    retries: int
    elapsed_s: float


@dataclass(frozen=True)
class UploadFailed:
    """The upload ended without acceptance; ``result`` is the vehicle's MAV_MISSION_RESULT
    when it refused, None when the link gave out."""

    reason: str
    result: int | None


@dataclass(frozen=True)
class DownloadCompleted:
    """The vehicle's whole mission was read."""

    items: tuple[MissionItem, ...]
    retries: int = 0
    elapsed_s: float = 0.0


@dataclass(frozen=True)
class DownloadFailed:
    """The download ended without the whole mission."""

    reason: str
    result: int | None


@dataclass(frozen=True)
class ClearCompleted:
    """The vehicle acknowledged MISSION_CLEAR_ALL."""

    retries: int


@dataclass(frozen=True)
class ClearFailed:
    """The vehicle refused MISSION_CLEAR_ALL or never answered."""

    reason: str
    result: int | None


@dataclass(frozen=True)
class SetCurrentCompleted:
    """The vehicle reported the requested item as current (MISSION_CURRENT)."""

    seq: int
    retries: int


@dataclass(frozen=True)
class SetCurrentFailed:
    """The vehicle never reported the requested item as current."""

    reason: str


TransferEvent = (
    UploadCompleted | UploadFailed | DownloadCompleted | DownloadFailed
    | ClearCompleted | ClearFailed | SetCurrentCompleted | SetCurrentFailed
)


# --- the machine every transfer shares

class Transfer:
    """What every GCS-side transfer shares: addressing, retry timer, events, and the
    bookkeeping of sends that feeds the round-trip estimator.

    A subclass names the messages it takes (``_MESSAGE_TYPES``), what it sends first
    (``_first_messages``; resent on each timer unless it says otherwise in
    ``_retry_messages``), how it answers (``_on_message``) and its failure event (``_fail``).
    Every message it sends goes through ``_sent(key, now)``, so that an answer can be
    timed (``_answered``) when, and only when, its request went out once (Karn's rule).
    """

    def __init__(
        self, target_system: int, target_component: int, own_system: int = 255, own_component: int = 190,
        timeouts: TransferTimeouts = TransferTimeouts(), mission_type: int = MAV_MISSION_TYPE_MISSION,
    ) -> None:
        self.target = (target_system, target_component)
        self.own = (own_system, own_component)
        self.timeouts = timeouts
        self.mission_type = mission_type
        # Fixed timers still learn the round trip, to tell a duplicate request from a repeat.
        self.rtt = timeouts.rtt if timeouts.rtt is not None else RttEstimator()
        self.retries = 0  # resends, silent waits and re-requests over the whole transfer
        self.resends = 0  # messages sent again (the timer's, and answers to repeated requests)
        self.ignored = 0
        self.ignored_reasons: Counter[str] = Counter()
        self.done = False
        self._misses = 0  # retries in a row without progress
        self._progress_at = 0.0  # when the vehicle last moved the transfer on
        self._started_at: float | None = None
        self._deadline: float | None = None
        self._events: list[TransferEvent] = []
        self._sends: dict[Hashable, list[float]] = {}  # what was sent -> when, each time

    # --- public entry points

    def start(self, now: float) -> list[Any]:
        """Begin the transfer; returns its first message(s)."""
        if self._started_at is not None:
            return []
        self._started_at = now
        self._progress(now)
        return self._first_messages(now)

    def next_timer(self) -> float | None:
        """Absolute time at which ``handle_timer`` wants to be called, or None."""
        if self.done or self._deadline is None or self._started_at is None:
            return None
        return min(self._deadline, self._started_at + self.timeouts.max_duration_s)

    def handle_timer(self, now: float) -> list[Any]:
        """Retry what is outstanding, or fail once retries are exhausted."""
        due = self.next_timer()
        if due is None or now < due:
            return []
        if self._started_at is not None and now >= self._started_at + self.timeouts.max_duration_s:
            self._fail("transfer took longer than %.0f s" % self.timeouts.max_duration_s, None)
            return []
        if self._out_of_patience(now):
            return self._exhausted(now)
        self._misses += 1
        self.retries += 1
        if self.timeouts.rtt is not None:
            self.rtt.timed_out()
        self._deadline = now + self._wait_s()
        return self._retry_messages(now)

    def handle_message(self, msg: Any, now: float) -> list[Any]:
        """Feed one decoded message from the link; returns the messages to send."""
        if self.done or self._started_at is None:
            return self._ignore("transfer not running") if self._is_mission_msg(msg) else []
        if not self._is_mission_msg(msg):
            return []
        if not self._from_target(msg):
            return self._ignore("not from the target or not addressed to us")
        try:
            return self._on_message(msg, now)
        except (AttributeError, TypeError, ValueError, OverflowError):
            return self._ignore("malformed message")

    def poll_events(self) -> list[TransferEvent]:
        """The events since the last call (at most one final event in all)."""
        events, self._events = self._events, []
        return events

    # --- for subclasses

    _MESSAGE_TYPES: frozenset[str] = frozenset()

    def _first_messages(self, now: float) -> list[Any]:
        raise NotImplementedError

    def _retry_messages(self, now: float) -> list[Any]:
        return self._first_messages(now)  # a one-message transfer says it again

    def _on_message(self, msg: Any, now: float) -> list[Any]:
        raise NotImplementedError

    def _wait_s(self) -> float:
        return self.rtt.rto_s if self.timeouts.rtt is not None else self.timeouts.item_timeout_s

    def _out_of_patience(self, now: float) -> bool:
        """Whether the timer at ``now`` ends the waiting (else it retries once more)."""
        return self._misses >= self.timeouts.max_retries and now - self._progress_at >= self.timeouts.patience_s

    def _exhausted(self, now: float) -> list[Any]:
        """Patience ran out: fail (an upload may start over instead)."""
        self._fail(f"no answer from the vehicle after {self._misses} retries", None)
        return []

    def _progress(self, now: float) -> None:
        """The vehicle moved the transfer on: restart the wait, the miss count and the back-off."""
        self._misses = 0
        self._progress_at = now
        self.rtt.progressed()
        self._deadline = now + self._wait_s()

    def _sent(self, key: Hashable, msg: Any, now: float) -> Any:
        """Note that ``msg`` (what ``key`` names) goes out at ``now``; returns it."""
        times = self._sends.setdefault(key, [])
        if times:
            self.resends += 1
        times.append(now)
        return msg

    def _last_sent_at(self, key: Hashable) -> float | None:
        times = self._sends.get(key)
        return times[-1] if times else None

    def _times_sent(self, key: Hashable) -> int:
        """How often ``key`` went out since the sends were last forgotten."""
        return len(self._sends.get(key, ()))

    def _answered(self, key: Hashable, now: float) -> None:
        """The answer to ``key`` arrived: one round-trip sample if it was sent once (Karn)."""
        times = self._sends.get(key)
        if times is not None and len(times) == 1:
            self.rtt.sample(now - times[0])

    def _forget_sends(self) -> None:
        self._sends.clear()

    def _elapsed(self, now: float) -> float:
        return now - (self._started_at if self._started_at is not None else now)

    def _finish(self, event: TransferEvent) -> None:
        self.done = True
        self._events.append(event)

    def _fail(self, reason: str, result: int | None) -> None:
        raise NotImplementedError

    def _ignore(self, reason: str) -> list[Any]:
        self.ignored += 1
        self.ignored_reasons[reason] += 1
        return []

    def _is_mission_msg(self, msg: Any) -> bool:
        return msg.get_type() in self._MESSAGE_TYPES

    def _from_target(self, msg: Any) -> bool:
        sysid, compid = src_of(msg)
        if sysid != self.target[0] or self.target[1] not in (compid, MAV_COMP_ID_ALL):
            return False
        if msg.get_type() == "MISSION_CURRENT":  # broadcast, carries no target
            return True
        return addressed_to(msg, *self.own) and mission_type_of(msg) == self.mission_type

    def _ack(self, result: int) -> Any:
        return mission_ack(self.target, result, self.mission_type)
