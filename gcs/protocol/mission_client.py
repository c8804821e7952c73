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

    The vehicle's requests lead: each first MISSION_REQUEST(_INT) is answered with the
    item it names. A repeat of a request is answered again only when it can be a
    reaction to our answer (it arrives at least ``duplicate_window_s`` after the item
    went out): a repeat the vehicle sent before our answer could reach it is a
    duplicate, answered already. What expects an answer is resent, one message per
    timeout (mavlink.io "Timeouts and retries"): the COUNT until the first request,
    then the item last sent. So at most one resend is ever in flight.

    The two autopilots differ in what such a resend meets (docs/sources/mission-protocol.md):
    ArduPilot answers an item it already has with MAV_MISSION_INVALID_SEQUENCE, which
    after our resend of item s can only mean it awaits s + 1 and its request was lost:
    item s + 1 is sent at once, not after ArduPilot's own 1 s re-request. PX4 ignores the
    duplicate and re-requests on its 250 ms timer. The COUNT is never resent once a
    request came (ArduPilot would restart the upload, PX4 answer MAV_MISSION_ERROR). One
    resent while the first request was on its way may still restart ArduPilot's upload:
    its request for item 0 after a later one is read as that restart (``_on_count_restarted``).

    Success is only MAV_MISSION_ACCEPTED from the target, for this mission type, after
    every item has been sent since the last COUNT. A vehicle that has left the upload
    (MAV_MISSION_ERROR: ArduPilot's answer to an item when it is not receiving, e.g.
    after its ACCEPTED was lost; OPERATION_CANCELLED; or silence after the last item)
    is sent a new COUNT and the upload runs again, at most ``max_restarts`` times: an
    ACCEPTED that never arrived is never assumed. An ERROR before the first request
    (PX4 busy, or a stale answer) is waited out by the COUNT's timer instead. Other
    refusals end the transfer.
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
        self.requested: set[int] = set()  # seqs the vehicle asked for since the last COUNT
        self.last_sent: int | None = None  # the highest seq requested since the last COUNT
        self.restarts = 0  # COUNTs sent again after the vehicle left the upload
        self.pushes = 0  # items sent on an INVALID_SEQUENCE (their request was lost)
        self.answers_duplicates = False  # the vehicle said INVALID_SEQUENCE (ArduPilot does; PX4 never)
        self.last_result: int | None = None
        self._pushable = False  # the timer resent the last item and no request came since
        self._after_restart = False  # until the new COUNT's request 0, older requests may arrive

    @property
    def _all_sent(self) -> bool:
        return len(self.sent) == len(self.items)

    def _count_msg(self, now: float) -> Any:
        msg = DIALECT.MAVLink_mission_count_message(*self.target, len(self.items), self.mission_type)
        return self._sent("count", msg, now)

    def _item_msg(self, seq: int, now: float) -> Any:
        self.sent.add(seq)
        return self._sent(("item", seq), self.items[seq].to_msg(*self.target), now)

    def _first_messages(self, now: float) -> list[Any]:
        return [self._count_msg(now)]

    def _retry_messages(self, now: float) -> list[Any]:
        if self.last_sent is None:
            return [self._count_msg(now)]  # no request yet: the COUNT or its answer was lost
        nxt = self.last_sent + 1
        if self._misses % 2 == 0 and nxt < len(self.items) and not self.answers_duplicates:
            # Our resend of the last item met silence too, from a vehicle that ignores a
            # duplicate without a word (PX4): it may have the item and its request for the
            # next be lost, so every other timeout offers the next item instead.
            self._pushable = False
            return [self._item_msg(nxt, now)]
        self._pushable = True
        return [self._item_msg(self.last_sent, now)]

    def _out_of_patience(self, now: float) -> bool:
        if self._misses < self.timeouts.max_retries:
            return False
        quiet_s = now - self._progress_at
        if self.last_sent is None or self._all_sent:
            return quiet_s >= self.timeouts.patience_s
        # Items outstanding: the vehicle re-requests on its own until it cancels.
        return quiet_s >= max(self.timeouts.vehicle_cancel_s, self.timeouts.patience_s)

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
        self.requested.clear()
        self.last_sent = None
        self._forget_sends()
        self._pushable, self._after_restart = False, True
        self._progress(now)
        return [self._count_msg(now)]

    def _on_message(self, msg: Any, now: float) -> list[Any]:
        if msg.get_type() == "MISSION_ACK":
            return self._on_ack(int(msg.type), now)
        seq = int(msg.seq)
        if not 0 <= seq < len(self.items):
            return self._ignore("request for an item we do not have")
        if self._after_restart and seq != 0:
            return self._ignore("request from before the restart")
        self._pushable = False
        if seq == 0 and seq in self.requested and self._times_sent("count") > 1 and (self.last_sent or 0) > 0:
            return self._on_count_restarted(now)
        if seq in self.requested:
            return self._on_repeat(seq, now)
        self.requested.add(seq)  # the vehicle has everything before seq
        self._after_restart = False
        self._answered("count" if seq == 0 else ("item", seq - 1), now)
        self._progress(now)
        self.last_sent = seq if self.last_sent is None else max(self.last_sent, seq)
        if self._is_duplicate(seq, now):
            return []  # pushed a moment ago: that answers this request
        return [self._item_msg(seq, now)]

    def _on_count_restarted(self, now: float) -> list[Any]:
        """A request for item 0 after a later one, when our COUNT went out more than once: ArduPilot
        restarts an upload on each COUNT from the same GCS (docs/sources/mission-protocol.md), so the
        COUNT our timer resent reached it after its upload had begun, and it asks from 0 again. Item 0
        goes at once (not held back as a duplicate: ArduPilot re-requests only after 1 s) and the
        requests are counted afresh, so that its INVALID_SEQUENCE to the items sent for its older
        requests is not read as a lost request for the next one (which pushed items it had not asked
        for). A reordered old copy of the first request is answered as harmlessly: the vehicle's
        INVALID_SEQUENCE to that item changes nothing, and its own requests go on."""
        self.requested = {0}
        self.last_sent = 0
        self.retries += 1
        self._progress(now)
        return [self._item_msg(0, now)]

    def _is_duplicate(self, seq: int, now: float) -> bool:
        last = self._last_sent_at(("item", seq))
        return last is not None and now - last < self.rtt.duplicate_window_s

    def _on_repeat(self, seq: int, now: float) -> list[Any]:
        """A request for an item already sent: the item was lost, or this is a duplicate."""
        if self._is_duplicate(seq, now):
            return self._ignore("duplicate request")  # sent before our answer could arrive
        self.retries += 1  # the vehicle re-requested: the item or the next request was lost
        self._deadline = now + self._wait_s()  # answered now: no resend right after
        return [self._item_msg(seq, now)]

    def _on_ack(self, result: int, now: float) -> list[Any]:
        self.last_result = result
        if result == MAV_MISSION_ACCEPTED:
            if not self._all_sent:
                return self._ignore("ACCEPTED before every item was sent")
            self._answered(("item", len(self.items) - 1), now)
            self._finish(UploadCompleted(retries=self.retries, elapsed_s=self._elapsed(now)))
            return []
        if result == MAV_MISSION_INVALID_SEQUENCE:
            return self._on_invalid_sequence(now)
        if result in self._RESTART_RESULTS:
            if self.last_sent is None:
                return self._ignore("ERROR before the first request (busy, or about an older COUNT)")
            return self._restart(now, f"vehicle left the upload: {result_name(result)}", result)
        self._fail(f"vehicle refused the mission: {result_name(result)}", result)
        return []

    def _on_invalid_sequence(self, now: float) -> list[Any]:
        """Recoverable (mavlink.io). In answer to our resend of item s (one message in
        flight, so it answers that one) it means the vehicle has s and awaits a later
        item (ArduPilot asks in order, and only our COUNT restarts it): its request was
        lost, so s + 1 goes now, and the timer resends that one from now on (if the vehicle
        has it too, its INVALID_SEQUENCE to that resend moves on again). Otherwise (an
        answer to an offered next item, or an older copy) nothing changes."""
        self.answers_duplicates = True
        nxt = None if self.last_sent is None else self.last_sent + 1
        if not self._pushable or nxt is None or nxt >= len(self.items):
            return []
        # Only a timer's resend makes the next INVALID_SEQUENCE ours to read: a later one
        # may answer an older copy, so one push per resend, and the resends go on from nxt.
        self._pushable = False
        self.pushes += 1
        self._progress(now)
        self.last_sent = nxt
        return [self._item_msg(nxt, now)]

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

    def _first_messages(self, now: float) -> list[Any]:
        return [self._sent("list", DIALECT.MAVLink_mission_request_list_message(*self.target, self.mission_type), now)]

    def _request_next(self, now: float) -> Any:
        seq = len(self.received)
        return self._sent(("request", seq), DIALECT.MAVLink_mission_request_int_message(
            *self.target, seq, self.mission_type), now)

    def _retry_messages(self, now: float) -> list[Any]:
        return self._first_messages(now) if self.count is None else [self._request_next(now)]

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
        self._answered("list", now)
        self._progress(now)
        return self._next_or_finish(now)

    def _on_item(self, msg: Any, now: float) -> list[Any]:
        if self.count is None or int(msg.seq) != len(self.received):
            return self._ignore("item not the one requested")
        self._answered(("request", len(self.received)), now)
        self.received.append(MissionItem.from_msg(msg))
        self._progress(now)
        return self._next_or_finish(now)

    def _next_or_finish(self, now: float) -> list[Any]:
        if len(self.received) < (self.count or 0):
            return [self._request_next(now)]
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

    def _first_messages(self, now: float) -> list[Any]:
        return [self._sent("clear", DIALECT.MAVLink_mission_clear_all_message(*self.target, self.mission_type), now)]

    def _on_message(self, msg: Any, now: float) -> list[Any]:
        self._answered("clear", now)
        result = int(msg.type)
        if result == MAV_MISSION_ACCEPTED:
            self._finish(ClearCompleted(retries=self.retries))
        else:
            self._fail(f"vehicle refused to clear: {result_name(result)}", result)
        return []

    def _fail(self, reason: str, result: int | None) -> None:
        self._finish(ClearFailed(reason=reason, result=result))


class MissionSetCurrent(Transfer):
    """Make item ``seq`` current (MISSION_SET_CURRENT, expect MISSION_CURRENT == seq).

    MISSION_CURRENT is also streamed (about 1 Hz), so only one that can be the vehicle's
    reaction counts (issue 13): it arrives at least half a smoothed round trip after the
    first send (sooner, it left the vehicle before our request could reach it: a vehicle
    about to leave ``seq`` would look done with our request lost), and, where both the
    vehicle and the caller give a ``mission_id`` (MAVLink's plan id, 0 = not sent), it
    names the plan the caller expects, not the one flown before an upload.
    """

    _MESSAGE_TYPES = frozenset({"MISSION_CURRENT"})

    def __init__(
        self, target_system: int, target_component: int, seq: int, own_system: int = 255,
        own_component: int = 190, timeouts: TransferTimeouts = TransferTimeouts(), mission_id: int = 0,
    ) -> None:
        super().__init__(target_system, target_component, own_system, own_component, timeouts, MAV_MISSION_TYPE_MISSION)
        self.seq = seq
        self.mission_id = mission_id

    def _first_messages(self, now: float) -> list[Any]:
        return [self._sent("set", DIALECT.MAVLink_mission_set_current_message(*self.target, self.seq), now)]

    def _on_message(self, msg: Any, now: float) -> list[Any]:
        if int(msg.seq) != self.seq:
            return self._ignore("MISSION_CURRENT for another item")
        if self._elapsed(now) < 0.5 * (self.rtt.srtt_s or 0.0):
            return self._ignore("MISSION_CURRENT sent before our request could arrive")
        their_id = int(getattr(msg, "mission_id", 0) or 0)
        if self.mission_id and their_id and their_id != self.mission_id:
            return self._ignore("MISSION_CURRENT of another plan")
        self._answered("set", now)
        self._finish(SetCurrentCompleted(seq=self.seq, retries=self.retries))
        return []

    def _fail(self, reason: str, result: int | None) -> None:
        self._finish(SetCurrentFailed(reason=reason))
