"""The MAVLink command protocol (COMMAND_LONG / COMMAND_INT -> COMMAND_ACK), GCS side.

Rules for this module: ``CommandSender`` is a sans-IO state machine for any number of
commands in flight. ``send_long``/``send_int``, ``handle_message`` and ``handle_timer``
take ``now`` (s, the caller's wall clock) and return messages to send; the caller
calls ``handle_timer`` at ``next_timer()`` and drains events with ``poll_events()``.
An ACK is matched on (target sysid, target compid, command id), never on its message
type alone, so one vehicle's ACK never satisfies another's wait. An ACK nobody waits
for is counted in ``ignored`` and changes nothing; nothing here raises into the caller.
"""
from __future__ import annotations

import math
from collections import Counter
from dataclasses import dataclass, field
from typing import Any, Callable, Sequence

from gcs.protocol.mission_types import DIALECT, MAV_COMP_ID_ALL, src_of
from gcs.protocol.rtt import RttEstimator

MAV_RESULT_ACCEPTED = DIALECT.MAV_RESULT_ACCEPTED
MAV_RESULT_IN_PROGRESS = DIALECT.MAV_RESULT_IN_PROGRESS

# mavlink.io command protocol: resend with ``confirmation`` incremented when no ACK
# arrives; after MAV_RESULT_IN_PROGRESS stop resending and wait for the final ACK.
# The numbers are ours (MAVSDK and QGC use 0.5-3 s and 3-5 retries).
DEFAULT_ACK_TIMEOUT_S = 1.0
DEFAULT_RETRIES = 3
DEFAULT_IN_PROGRESS_TIMEOUT_S = 10.0
# However often the vehicle repeats MAV_RESULT_IN_PROGRESS, a command waits at most this long
# (s) after its first IN_PROGRESS (issue 13: a repeating vehicle kept one pending forever).
# Our commands (modes, takeoff, reposition, mission start) take seconds, not minutes.
DEFAULT_MAX_IN_PROGRESS_S = 60.0
MAX_CONFIRMATION = 255  # a uint8 field
# A paced command (``CommandTimeouts.paced``) gives up only after this long (s) unanswered as
# well, so a short RTO does not give up on a vehicle that stalls for a moment.
PACED_PATIENCE_S = 2.0
PACED_RETRIES_CAP = 100  # resends at most, however lossy the link
TARGET_FAILURE_P = 1e-3  # paced retries: all of them failing is this unlikely


@dataclass(frozen=True)
class CommandTimeouts:
    """``ack_timeout_s``: wait (s) for COMMAND_ACK before resending. ``max_retries``:
    resends before giving up. ``in_progress_timeout_s``: wait (s) for the final ACK
    after the last MAV_RESULT_IN_PROGRESS, and ``max_in_progress_s`` after the first one
    at most, however often it is repeated. ``rtt``: the vehicle's round-trip estimator;
    when given, the wait is its RTO (backed off on timeouts in a row) and every ACK to
    a command sent once feeds it a sample. ``patience_s``: time (s) since the first send
    the command also waits out before ``max_retries`` ends it (0: the retries alone)."""

    ack_timeout_s: float = DEFAULT_ACK_TIMEOUT_S
    max_retries: int = DEFAULT_RETRIES
    in_progress_timeout_s: float = DEFAULT_IN_PROGRESS_TIMEOUT_S
    max_in_progress_s: float = DEFAULT_MAX_IN_PROGRESS_S
    rtt: RttEstimator | None = field(default=None, compare=False)
    patience_s: float = 0.0

    @classmethod
    def paced(cls, rtt: RttEstimator, loss: float) -> CommandTimeouts:
        """Timeouts paced by the vehicle's estimator on a link losing ``loss`` each way:
        enough resends that all failing is below ``TARGET_FAILURE_P`` (a command is one
        frame each way), and at least ``PACED_PATIENCE_S`` of them. Tells ``rtt`` the loss."""
        rtt.expect_loss(loss)
        p = min(max(loss if math.isfinite(loss) else 1.0, 0.0), 0.99)
        fail = 1.0 - (1.0 - p) ** 2
        needed = DEFAULT_RETRIES if fail <= 0 else math.ceil(math.log(TARGET_FAILURE_P) / math.log(fail)) - 1
        retries = min(max(needed, DEFAULT_RETRIES), PACED_RETRIES_CAP)
        return cls(ack_timeout_s=rtt.rto_s, max_retries=retries, rtt=rtt, patience_s=PACED_PATIENCE_S)

    def wait_s(self) -> float:
        """The wait (s) before the next resend: the estimator's RTO, else ``ack_timeout_s``."""
        return self.rtt.rto_s if self.rtt is not None else self.ack_timeout_s


@dataclass(frozen=True)
class CommandKey:
    """What an ACK is matched on."""

    target_system: int
    target_component: int
    command: int


@dataclass(frozen=True)
class CommandAccepted:
    """The target acknowledged the command with MAV_RESULT_ACCEPTED."""

    key: CommandKey
    retries: int
    elapsed_s: float


@dataclass(frozen=True)
class CommandInProgress:
    """The target is working on the command (MAV_RESULT_IN_PROGRESS); ``progress`` is
    the percentage it reported (255: unknown)."""

    key: CommandKey
    progress: int


@dataclass(frozen=True)
class CommandFailed:
    """The command ended without acceptance: ``result`` is the target's MAV_RESULT, or
    None on timeout or when the same command was already in flight."""

    key: CommandKey
    result: int | None
    reason: str


CommandEvent = CommandAccepted | CommandInProgress | CommandFailed


@dataclass
class _Pending:
    build: Callable[[int], Any]  # confirmation -> a fresh message
    sent_at: float
    deadline: float
    retries: int = 0
    in_progress: bool = False
    in_progress_since: float = 0.0  # when the first MAV_RESULT_IN_PROGRESS came


def result_name(result: int | None) -> str:
    """A MAV_RESULT value as its enum name."""
    if result is None:
        return "timeout"
    entry = DIALECT.enums["MAV_RESULT"].get(result)
    return entry.name if entry is not None else f"MAV_RESULT({result})"


class CommandSender:
    """Commands in flight from one ground station, each until its final ACK or timeout."""

    def __init__(
        self, own_system: int = 255, own_component: int = 190, timeouts: CommandTimeouts = CommandTimeouts()
    ) -> None:
        self.own = (own_system, own_component)
        self.timeouts = timeouts
        self.ignored = 0
        self.ignored_reasons: Counter[str] = Counter()
        self._pending: dict[CommandKey, _Pending] = {}
        self._events: list[CommandEvent] = []

    @property
    def pending(self) -> frozenset[CommandKey]:
        """The commands waiting for their final ACK."""
        return frozenset(self._pending)

    def send_long(
        self, target_system: int, target_component: int, command: int, params: Sequence[float], now: float
    ) -> list[Any]:
        """Send COMMAND_LONG with up to seven ``params`` (the rest are 0)."""
        p = [float(v) for v in params][:7] + [0.0] * max(0, 7 - len(params))
        def build(confirmation: int) -> Any:
            return DIALECT.MAVLink_command_long_message(
                target_system, target_component, command, min(confirmation, MAX_CONFIRMATION), *p
            )

        return self._start(CommandKey(target_system, target_component, command), build, now)

    def send_int(
        self, target_system: int, target_component: int, command: int, now: float, *,
        frame: int = DIALECT.MAV_FRAME_GLOBAL, params: Sequence[float] = (), x: int = 0, y: int = 0,
        z: float = 0.0,
    ) -> list[Any]:
        """Send COMMAND_INT (``x``/``y`` lat/lon deg * 1e7, ``z`` m; params 1-4)."""
        p = [float(v) for v in params][:4] + [0.0] * max(0, 4 - len(params))
        def build(confirmation: int) -> Any:  # COMMAND_INT has no confirmation field: resent as is
            return DIALECT.MAVLink_command_int_message(
                target_system, target_component, frame, command, 0, 0, *p, x, y, z
            )

        return self._start(CommandKey(target_system, target_component, command), build, now)

    def _start(self, key: CommandKey, build: Callable[[int], Any], now: float) -> list[Any]:
        if key in self._pending:
            # mavlink.io: one command of an id at a time per target; a second one
            # could not be told apart from the first by its ACK.
            self._events.append(CommandFailed(key, None, "the same command is already in flight"))
            return []
        self._pending[key] = _Pending(build, now, now + self.timeouts.wait_s())
        return [build(0)]

    def next_timer(self) -> float | None:
        """Absolute time at which ``handle_timer`` wants to be called, or None."""
        return min((p.deadline for p in self._pending.values()), default=None)

    def handle_timer(self, now: float) -> list[Any]:
        """Resend what is due, and fail what has run out of retries."""
        out: list[Any] = []
        for key, p in list(self._pending.items()):
            if now < p.deadline:
                continue
            if p.in_progress or self._out_of_patience(p, now):
                del self._pending[key]
                self._events.append(CommandFailed(key, None, self._why_failed(p, now)))
                continue
            p.retries += 1
            if self.timeouts.rtt is not None:
                self.timeouts.rtt.timed_out()
            p.deadline = now + self.timeouts.wait_s()
            out.append(p.build(p.retries))  # COMMAND_LONG: confirmation = resends so far
        return out

    def _why_failed(self, p: _Pending, now: float) -> str:
        if not p.in_progress:
            return f"no ACK after {p.retries} retries"
        if now - p.in_progress_since >= self.timeouts.max_in_progress_s:
            return f"still IN_PROGRESS after {self.timeouts.max_in_progress_s:.0f} s"
        return "no final ACK after IN_PROGRESS"

    def _out_of_patience(self, p: _Pending, now: float) -> bool:
        return p.retries >= self.timeouts.max_retries and now - p.sent_at >= self.timeouts.patience_s

    def handle_message(self, msg: Any, now: float) -> list[Any]:
        """Feed one decoded message; only COMMAND_ACKs matter here. Returns []."""
        if msg.get_type() != "COMMAND_ACK":
            return []
        try:
            key = self._match(msg)
        except (AttributeError, TypeError, ValueError):
            key = None
        if key is None:
            self.ignored += 1
            self.ignored_reasons["ACK nobody waits for"] += 1
            return []
        self._on_ack(key, int(msg.result), int(getattr(msg, "progress", 0) or 0), now)
        return []

    def _match(self, ack: Any) -> CommandKey | None:
        ts = int(getattr(ack, "target_system", 0) or 0)
        tc = int(getattr(ack, "target_component", 0) or 0)
        # MAVLink 1 senders leave the target extension out (0): accept those.
        if ts not in (0, self.own[0]) or tc not in (0, self.own[1]):
            return None
        sysid, compid = src_of(ack)
        for key in (CommandKey(sysid, compid, ack.command), CommandKey(sysid, MAV_COMP_ID_ALL, ack.command)):
            if key in self._pending:
                return key
        return None

    def _on_ack(self, key: CommandKey, result: int, progress: int, now: float) -> None:
        p = self._pending[key]
        rtt = self.timeouts.rtt
        if rtt is not None and not p.in_progress:
            if p.retries == 0:
                rtt.sample(now - p.sent_at)  # Karn: only a command sent once is timed
            rtt.progressed()
        if result == MAV_RESULT_IN_PROGRESS:
            if not p.in_progress:
                p.in_progress, p.in_progress_since = True, now
            bound = p.in_progress_since + self.timeouts.max_in_progress_s
            p.deadline = min(now + self.timeouts.in_progress_timeout_s, bound)
            self._events.append(CommandInProgress(key, progress))
            return
        del self._pending[key]
        if result == MAV_RESULT_ACCEPTED:
            self._events.append(CommandAccepted(key, p.retries, now - p.sent_at))
        else:
            self._events.append(CommandFailed(key, result, f"refused: {result_name(result)}"))

    def poll_events(self) -> list[CommandEvent]:
        """The events since the last call, oldest first."""
        events, self._events = self._events, []
        return events
