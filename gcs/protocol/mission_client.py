"""The ground-station side of the MAVLink mission protocol: one object per transfer.

Rules for this module: a transfer (``MissionUpload``, ``MissionDownload``,
``MissionClear``, ``MissionSetCurrent``) is a sans-IO state machine. ``start(now)``,
``handle_message(msg, now)`` and ``handle_timer(now)`` return the messages to send;
the caller calls ``handle_timer`` at ``next_timer()`` and drains events with
``poll_events()``. Exactly one final event (``...Completed`` or ``...Failed``) ends a
transfer, after which it ignores everything. A message that is not from the target,
not addressed to us, of another mission type or not expected now is counted in
``ignored`` and changes nothing; nothing here raises into the caller.
"""
from __future__ import annotations

from typing import Any, Sequence

from gcs.protocol.mission_transfer import (
    ClearCompleted,
    ClearFailed,
    DownloadCompleted,
    DownloadFailed,
    SetCurrentCompleted,
    SetCurrentFailed,
    Transfer,
    TransferTimeouts,
    UploadCompleted,
    UploadFailed,
)
from gcs.protocol.mission_types import (
    DIALECT,
    MAV_MISSION_ACCEPTED,
    MAV_MISSION_ERROR,
    MAV_MISSION_INVALID_SEQUENCE,
    MAV_MISSION_OPERATION_CANCELLED,
    MAV_MISSION_TYPE_MISSION,
    MissionItem,
    result_name,
)


def _check_items(items: Sequence[MissionItem], mission_type: int) -> tuple[MissionItem, ...]:
    out = tuple(items)
    for i, it in enumerate(out):
        if it.seq != i:
            raise ValueError(f"mission item {i} has seq {it.seq}; number items 0, 1, ...")
        if it.mission_type != mission_type:
            raise ValueError(f"mission item {i} has mission_type {it.mission_type}, not {mission_type}")
    return out


class MissionUpload(Transfer):
    """Upload ``items`` to one vehicle (MISSION_COUNT, then answer its requests).

    Every MISSION_REQUEST(_INT) is answered with the item it names, a repeated request
    again (the item was lost). Items are never pushed ahead of a request, but, as the
    mavlink.io spec's "Timeouts and retries" has it, what expects an answer is resent
    when ``item_timeout_s`` expires: the COUNT until the first request, then the item
    last sent (a lost item costs one timeout, not the vehicle's 1 s re-request; a
    vehicle that already has it answers MAV_MISSION_INVALID_SEQUENCE and re-requests
    the next one itself). While items are outstanding the GCS waits at least
    ``vehicle_cancel_s`` without progress, as long as the vehicle would.

    Success is only MAV_MISSION_ACCEPTED from the target, for this mission type, after
    every item has been sent since the last COUNT. A vehicle that has left the upload
    (MAV_MISSION_ERROR: ArduPilot's answer to an item when it is not receiving, e.g.
    after its ACCEPTED was lost; OPERATION_CANCELLED; or silence after the last item)
    is sent a new COUNT and the upload runs again, at most ``max_restarts`` times: an
    ACCEPTED that never arrived is never assumed. Other refusals end the transfer.
    """

    _MESSAGE_TYPES = frozenset({"MISSION_REQUEST_INT", "MISSION_REQUEST", "MISSION_ACK"})
    _RESTART_RESULTS = frozenset({MAV_MISSION_ERROR, MAV_MISSION_OPERATION_CANCELLED})

    def __init__(
        self, target_system: int, target_component: int, items: Sequence[MissionItem],
        own_system: int = 255, own_component: int = 190,
        timeouts: TransferTimeouts = TransferTimeouts(), mission_type: int = MAV_MISSION_TYPE_MISSION,
    ) -> None:
        super().__init__(target_system, target_component, own_system, own_component, timeouts, mission_type)
        self.items = _check_items(items, mission_type)
        self.sent: set[int] = set()  # seqs sent since the last COUNT
        self.last_sent: int | None = None  # the highest seq requested since the last COUNT
        self.restarts = 0  # COUNTs sent again after the vehicle left the upload
        self.last_result: int | None = None

    @property
    def _all_sent(self) -> bool:
        return len(self.sent) == len(self.items)

    def _count_msg(self) -> Any:
        return DIALECT.MAVLink_mission_count_message(*self.target, len(self.items), self.mission_type)

    def _first_messages(self) -> list[Any]:
        return [self._count_msg()]

    def _retry_messages(self) -> list[Any]:
        if self.last_sent is None:
            return [self._count_msg()]  # no request yet: the COUNT or its answer was lost
        return [self.items[self.last_sent].to_msg(*self.target)]

    def _out_of_patience(self, now: float) -> bool:
        if self._misses < self.timeouts.max_retries:
            return False
        if self.last_sent is None or self._all_sent:
            return True
        # Items outstanding: the vehicle re-requests on its own until it cancels.
        return now - self._progress_at >= self.timeouts.vehicle_cancel_s

    def _exhausted(self, now: float) -> list[Any]:
        if self.last_sent is None:
            return super()._exhausted(now)
        return self._restart(now, f"no answer from the vehicle after {self._misses} retries", None)

    def _restart(self, now: float, why: str, result: int | None) -> list[Any]:
        """The vehicle is not (or may not be) in our upload any more: send COUNT again."""
        if self.restarts >= self.timeouts.max_restarts:
            self._fail(f"{why} (after {self.restarts} restarts)", result)
            return []
        self.restarts += 1
        self.retries += 1
        self.sent.clear()
        self.last_sent = None
        self._progress(now)
        return [self._count_msg()]

    def _on_message(self, msg: Any, now: float) -> list[Any]:
        if msg.get_type() == "MISSION_ACK":
            return self._on_ack(int(msg.type), now)
        seq = int(msg.seq)
        if not 0 <= seq < len(self.items):
            return self._ignore("request for an item we do not have")
        if seq in self.sent:
            self.retries += 1  # the vehicle re-requested: the item or the next request was lost
            self._deadline = now + self._wait_s()  # answered now: no resend right after
        else:
            self.sent.add(seq)
            self._progress(now)
        self.last_sent = seq if self.last_sent is None else max(self.last_sent, seq)
        return [self.items[seq].to_msg(*self.target)]

    def _on_ack(self, result: int, now: float) -> list[Any]:
        self.last_result = result
        if result == MAV_MISSION_ACCEPTED:
            if not self._all_sent:
                return self._ignore("ACCEPTED before every item was sent")
            self._finish(UploadCompleted(retries=self.retries, elapsed_s=self._elapsed(now)))
            return []
        if result == MAV_MISSION_INVALID_SEQUENCE:
            # Recoverable (mavlink.io): the vehicle has the item we resent and asks for
            # the one it awaits by itself. Not progress: the timer keeps running.
            return []
        if result in self._RESTART_RESULTS:
            return self._restart(now, f"vehicle left the upload: {result_name(result)}", result)
        self._fail(f"vehicle refused the mission: {result_name(result)}", result)
        return []

    def _fail(self, reason: str, result: int | None) -> None:
        self._finish(UploadFailed(reason=reason, result=result))


class MissionDownload(Transfer):
    """Read one vehicle's mission (REQUEST_LIST, COUNT, REQUEST_INT each, final ACK)."""

    _MESSAGE_TYPES = frozenset({"MISSION_COUNT", "MISSION_ITEM_INT", "MISSION_ITEM", "MISSION_ACK"})

    def __init__(
        self, target_system: int, target_component: int, own_system: int = 255,
        own_component: int = 190, timeouts: TransferTimeouts = TransferTimeouts(),
        mission_type: int = MAV_MISSION_TYPE_MISSION,
    ) -> None:
        super().__init__(target_system, target_component, own_system, own_component, timeouts, mission_type)
        self.count: int | None = None
        self.received: list[MissionItem] = []

    def _first_messages(self) -> list[Any]:
        return [DIALECT.MAVLink_mission_request_list_message(*self.target, self.mission_type)]

    def _request_next(self) -> Any:
        return DIALECT.MAVLink_mission_request_int_message(*self.target, len(self.received), self.mission_type)

    def _retry_messages(self) -> list[Any]:
        return self._first_messages() if self.count is None else [self._request_next()]

    def _on_message(self, msg: Any, now: float) -> list[Any]:
        kind = msg.get_type()
        if kind == "MISSION_ACK":
            return self._on_ack(int(msg.type))
        if kind == "MISSION_COUNT":
            return self._on_count(int(msg.count), now)
        return self._on_item(msg, now)

    def _on_count(self, count: int, now: float) -> list[Any]:
        if self.count is not None:
            return self._ignore("repeated MISSION_COUNT")
        self.count = count
        self._progress(now)
        return self._next_or_finish(now)

    def _on_item(self, msg: Any, now: float) -> list[Any]:
        if self.count is None or int(msg.seq) != len(self.received):
            return self._ignore("item not the one requested")
        self.received.append(MissionItem.from_msg(msg))
        self._progress(now)
        return self._next_or_finish(now)

    def _next_or_finish(self, now: float) -> list[Any]:
        if len(self.received) < (self.count or 0):
            return [self._request_next()]
        self._finish(DownloadCompleted(tuple(self.received), self.retries, self._elapsed(now)))
        return [self._ack(MAV_MISSION_ACCEPTED)]

    def _on_ack(self, result: int) -> list[Any]:
        if result == MAV_MISSION_ACCEPTED:
            return self._ignore("ACCEPTED during a download")
        self._fail(f"vehicle refused the download: {result_name(result)}", result)
        return []

    def _fail(self, reason: str, result: int | None) -> None:
        self._finish(DownloadFailed(reason=reason, result=result))


class MissionClear(Transfer):
    """Clear one vehicle's mission (MISSION_CLEAR_ALL, expect MISSION_ACK)."""

    _MESSAGE_TYPES = frozenset({"MISSION_ACK"})

    def _first_messages(self) -> list[Any]:
        return [DIALECT.MAVLink_mission_clear_all_message(*self.target, self.mission_type)]

    def _on_message(self, msg: Any, now: float) -> list[Any]:
        result = int(msg.type)
        if result == MAV_MISSION_ACCEPTED:
            self._finish(ClearCompleted(retries=self.retries))
        else:
            self._fail(f"vehicle refused to clear: {result_name(result)}", result)
        return []

    def _fail(self, reason: str, result: int | None) -> None:
        self._finish(ClearFailed(reason=reason, result=result))


class MissionSetCurrent(Transfer):
    """Make item ``seq`` current (MISSION_SET_CURRENT, expect MISSION_CURRENT == seq)."""

    _MESSAGE_TYPES = frozenset({"MISSION_CURRENT"})

    def __init__(
        self, target_system: int, target_component: int, seq: int, own_system: int = 255,
        own_component: int = 190, timeouts: TransferTimeouts = TransferTimeouts(),
    ) -> None:
        super().__init__(target_system, target_component, own_system, own_component, timeouts, MAV_MISSION_TYPE_MISSION)
        self.seq = seq

    def _first_messages(self) -> list[Any]:
        return [DIALECT.MAVLink_mission_set_current_message(*self.target, self.seq)]

    def _on_message(self, msg: Any, now: float) -> list[Any]:
        if int(msg.seq) != self.seq:
            return self._ignore("MISSION_CURRENT for another item")
        self._finish(SetCurrentCompleted(seq=self.seq, retries=self.retries))
        return []

    def _fail(self, reason: str, result: int | None) -> None:
        self._finish(SetCurrentFailed(reason=reason))
