"""The vehicle side of the MAVLink mission protocol, as a sans-IO state machine.

Rules for this module: ``MissionServer`` takes decoded messages and ``now`` (seconds,
the caller's wall clock) and returns the messages to send; the caller re-arms one timer
at ``next_timer()`` and drains events with ``poll_events()``. A message that is not for
this vehicle, or that the protocol does not allow in the current state, is ignored,
counted in ``ignored`` and leaves the state unchanged: nothing here raises into the
caller. Behaviour follows ArduPilot's ``libraries/GCS_MAVLink/MissionItemProtocol.cpp``
(``autopilot = "ardupilot"``); ``mission_server_px4.Px4MissionServer`` keeps PX4's rules.
"""
from __future__ import annotations

from collections import Counter
from dataclasses import dataclass, field
from typing import Any, Callable

from gcs.protocol.mission_types import (
    DIALECT,
    KNOWN_FRAMES,
    MAV_MISSION_ACCEPTED,
    MAV_MISSION_DENIED,
    MAV_MISSION_ERROR,
    MAV_MISSION_INVALID_SEQUENCE,
    MAV_MISSION_OPERATION_CANCELLED,
    MAV_MISSION_TYPE_ALL,
    MAV_MISSION_TYPE_FENCE,
    MAV_MISSION_TYPE_MISSION,
    MAV_MISSION_TYPE_RALLY,
    MAV_MISSION_UNSUPPORTED,
    MAV_MISSION_UNSUPPORTED_FRAME,
    MissionItem,
    addressed_to,
    mission_ack,
    mission_type_of,
    src_of,
)

# ArduPilot MissionItemProtocol: re-request the awaited item after 1000 ms without it
# (wp_recv_timeout_ms) and give the upload up after 8000 ms (upload_timeout_ms).
REREQUEST_S = 1.0
UPLOAD_CANCEL_S = 8.0
# MAV_MISSION_NO_SPACE is answered to a MISSION_COUNT above this many items.
DEFAULT_MAX_ITEMS = 1000  # our bound (ArduPilot's depends on the board's storage)
MAV_MISSION_NO_SPACE = DIALECT.MAV_MISSION_NO_SPACE
KNOWN_COMMANDS = frozenset(DIALECT.enums["MAV_CMD"].keys())


@dataclass(frozen=True)
class MissionUploaded:
    """A complete new mission was accepted (it replaced the old one)."""

    items: tuple[MissionItem, ...]


@dataclass(frozen=True)
class MissionCleared:
    """The mission was cleared (MISSION_CLEAR_ALL, or an upload of zero items)."""


@dataclass(frozen=True)
class CurrentSet:
    """The current mission item was set to ``seq`` by the GCS."""

    seq: int


@dataclass(frozen=True)
class MissionUploadCancelled:
    """An upload stopped before completion; the old mission was kept."""

    reason: str


ServerEvent = MissionUploaded | MissionCleared | CurrentSet | MissionUploadCancelled


@dataclass
class _Receiving:
    """An upload in progress from one GCS."""

    sender: tuple[int, int]
    count: int
    mission_type: int
    last_request_at: float
    last_receive_at: float
    received: list[MissionItem] = field(default_factory=list)

    @property
    def next_seq(self) -> int:
        return len(self.received)


class MissionServer:
    """The vehicle side: keeps the accepted mission and runs uploads and downloads.

    ``items`` is the accepted mission (a partial upload never changes it) and
    ``current_seq`` the item being flown. Replies go to the sender's sysid/compid.
    """

    autopilot = "ardupilot"  # whose rules these are (docs/sources/mission-protocol.md)

    def __init__(self, system_id: int, component_id: int, max_items: int = DEFAULT_MAX_ITEMS) -> None:
        self.system_id = system_id
        self.component_id = component_id
        self.max_items = max_items
        self.items: tuple[MissionItem, ...] = ()
        self.current_seq = 0
        self.ignored = 0
        self.ignored_reasons: Counter[str] = Counter()
        # items the uploader sent again that this side already has (its own resend after a
        # lost request or ACK): answered by the rules, but the normal cost of a lossy link,
        # not hostile input, so counted apart from ``ignored``
        self.duplicates = 0
        self._done: tuple[tuple[int, int], int, int] | None = None  # the last upload: (sender, count, type)
        self._upload: _Receiving | None = None
        self._events: list[ServerEvent] = []
        self._handlers: dict[str, Callable[[Any, float], list[Any]]] = {
            "MISSION_COUNT": self._on_count,
            "MISSION_ITEM_INT": self._on_item,
            "MISSION_ITEM": self._on_item,
            "MISSION_REQUEST_LIST": self._on_request_list,
            "MISSION_REQUEST_INT": self._on_request,
            "MISSION_REQUEST": self._on_request,
            "MISSION_ACK": self._on_ack,
            "MISSION_CLEAR_ALL": self._on_clear_all,
            "MISSION_SET_CURRENT": self._on_set_current,
        }

    # --- public entry points

    @property
    def receiving(self) -> bool:
        """Whether an upload is in progress."""
        return self._upload is not None

    def handle_message(self, msg: Any, now: float) -> list[Any]:
        """Feed one decoded message; returns the messages to send (maybe none).

        Messages of other protocols are passed over silently; mission messages that
        are not for this vehicle or not allowed now are counted in ``ignored``.
        """
        handler = self._handlers.get(msg.get_type())
        if handler is None:
            return []
        if not addressed_to(msg, self.system_id, self.component_id):
            return self._ignore("not addressed to this vehicle")
        try:
            return handler(msg, now)
        except (AttributeError, TypeError, ValueError, OverflowError):
            return self._ignore("malformed message")

    def next_timer(self) -> float | None:
        """Absolute time at which ``handle_timer`` wants to be called, or None."""
        up = self._upload
        if up is None:
            return None
        return min(up.last_request_at + REREQUEST_S, up.last_receive_at + UPLOAD_CANCEL_S)

    def handle_timer(self, now: float) -> list[Any]:
        """Re-request the awaited item, or cancel a stalled upload."""
        up = self._upload
        if up is None:
            return []
        if now >= up.last_receive_at + UPLOAD_CANCEL_S:
            self._cancel("no item received for %.0f s" % UPLOAD_CANCEL_S)
            return [mission_ack(up.sender, MAV_MISSION_OPERATION_CANCELLED, up.mission_type)]
        if now >= up.last_request_at + REREQUEST_S:
            up.last_request_at = now
            return [self._request(up)]
        return []

    def poll_events(self) -> list[ServerEvent]:
        """The events since the last call, oldest first."""
        events, self._events = self._events, []
        return events

    def set_current(self, seq: int) -> bool:
        """Make ``seq`` the current item (also for MAV_CMD_DO_SET_MISSION_CURRENT).

        Returns False, changing nothing, when ``seq`` is not an item of the mission.
        """
        if not 0 <= seq < len(self.items):
            return False
        self.current_seq = seq
        self._events.append(CurrentSet(seq))
        return True

    def mission_current_msg(self) -> Any:
        """A MISSION_CURRENT message for the current item (the stub streams these)."""
        return DIALECT.MAVLink_mission_current_message(self.current_seq, len(self.items))

    # --- upload

    def _on_count(self, msg: Any, now: float) -> list[Any]:
        sender, mtype, count = src_of(msg), mission_type_of(msg), int(msg.count)
        up = self._upload
        if up is not None and up.sender != sender:
            # ArduPilot: one upload at a time; a second uploader is DENIED.
            return [mission_ack(sender, MAV_MISSION_DENIED, mtype)]
        # The same GCS again (e.g. a resent COUNT): ArduPilot starts over, whatever the count.
        return self._begin_upload(sender, mtype, count, now)

    def _begin_upload(self, sender: tuple[int, int], mtype: int, count: int, now: float) -> list[Any]:
        """A COUNT that may start an upload: refused, an empty mission, or request 0."""
        if mtype != MAV_MISSION_TYPE_MISSION:
            return [mission_ack(sender, MAV_MISSION_UNSUPPORTED, mtype)]
        if count > self.max_items:
            return [mission_ack(sender, MAV_MISSION_NO_SPACE, mtype)]
        self._upload = None
        if count == 0:
            self._clear()
            return [mission_ack(sender, MAV_MISSION_ACCEPTED, mtype)]
        self._upload = _Receiving(sender, count, mtype, now, now)
        return [self._request(self._upload)]

    def _on_item(self, msg: Any, now: float) -> list[Any]:
        up = self._upload
        if up is None:
            # ArduPilot (GCS_MAVLINK::handle_mission_item): not receiving, so MAV_MISSION_ERROR;
            # a GCS that resends its last item after our ACCEPTED was lost hears this.
            if not self._resent_after_done(msg):
                self._count_ignored("item outside an upload")
            return [mission_ack(src_of(msg), MAV_MISSION_ERROR, mission_type_of(msg))]
        if up.sender != src_of(msg) or mission_type_of(msg) != up.mission_type:
            return self._ignore("item outside an upload from its sender")
        item = MissionItem.from_msg(msg)
        if item.seq != up.next_seq:
            # ArduPilot answers out-of-order items with INVALID_SEQUENCE and keeps going.
            self._count_out_of_sequence(item.seq, up)
            return [mission_ack(up.sender, MAV_MISSION_INVALID_SEQUENCE, up.mission_type)]
        return self._take_item(up, item, now)

    def _take_item(self, up: _Receiving, item: MissionItem, now: float) -> list[Any]:
        """The awaited item: refused (the upload ends), or kept and the next one requested."""
        refusal = self._refusal(item)
        if refusal is not None:
            self._cancel("item %d refused" % item.seq)
            return [mission_ack(up.sender, refusal, up.mission_type)]
        up.received.append(item)
        up.last_receive_at = now
        if up.next_seq < up.count:
            up.last_request_at = now
            return [self._request(up)]
        return self._complete(up)

    @staticmethod
    def _refusal(item: MissionItem) -> int | None:
        """The MAV_MISSION_RESULT refusing ``item``, or None when it is acceptable."""
        if item.frame not in KNOWN_FRAMES:
            return MAV_MISSION_UNSUPPORTED_FRAME
        if item.command not in KNOWN_COMMANDS:
            return MAV_MISSION_UNSUPPORTED
        return None

    def _resent_after_done(self, msg: Any) -> bool:
        """Whether an item outside any upload is one of the last upload's, from its sender
        (counted as a duplicate); anything else is for the caller to ignore."""
        done = self._done
        if done is None or (src_of(msg), mission_type_of(msg)) != (done[0], done[2]) or not 0 <= msg.seq < done[1]:
            return False
        self.duplicates += 1
        return True

    def _count_out_of_sequence(self, seq: int, up: _Receiving) -> None:
        """An item that is not the one awaited: one already received is a duplicate, a later one ignored."""
        if 0 <= seq < up.next_seq:
            self.duplicates += 1
        else:
            self._count_ignored("item out of sequence")

    def _complete(self, up: _Receiving) -> list[Any]:
        self._done = (up.sender, up.count, up.mission_type)
        self._upload = None
        self.items = tuple(up.received)
        flagged = [it.seq for it in self.items if it.current]
        self.current_seq = flagged[0] if flagged else 0
        self._events.append(MissionUploaded(self.items))
        return [mission_ack(up.sender, MAV_MISSION_ACCEPTED, up.mission_type)]

    def _request(self, up: _Receiving) -> Any:
        return DIALECT.MAVLink_mission_request_int_message(
            up.sender[0], up.sender[1], up.next_seq, up.mission_type
        )

    def _cancel(self, reason: str) -> None:
        self._upload = None
        self._events.append(MissionUploadCancelled(reason))

    # --- download

    def _on_request_list(self, msg: Any, now: float) -> list[Any]:
        sender, mtype = src_of(msg), mission_type_of(msg)
        if mtype == MAV_MISSION_TYPE_MISSION:
            count = len(self.items)
        elif mtype in (MAV_MISSION_TYPE_FENCE, MAV_MISSION_TYPE_RALLY):
            count = 0  # no fence or rally points are kept; ground stations ask on connect
        else:
            return self._ignore("REQUEST_LIST for an unknown mission type")
        return [DIALECT.MAVLink_mission_count_message(sender[0], sender[1], count, mtype)]

    def _on_request(self, msg: Any, now: float) -> list[Any]:
        seq = int(msg.seq)
        if mission_type_of(msg) != MAV_MISSION_TYPE_MISSION or not 0 <= seq < len(self.items):
            return self._ignore("request for an item that does not exist")
        sender, item = src_of(msg), self.items[seq]
        if msg.get_type() == "MISSION_REQUEST":
            return [item.to_legacy_msg(*sender)]
        return [item.to_msg(*sender)]

    def _on_ack(self, msg: Any, now: float) -> list[Any]:
        up = self._upload
        if up is not None and up.sender == src_of(msg) and mission_type_of(msg) == up.mission_type:
            # The uploading GCS gave up (mavlink.io: an ACK from the GCS cancels).
            self._cancel("cancelled by the GCS")
        # Otherwise it ends a download: downloads keep no state, nothing to do.
        return []

    # --- clear and set current

    def _on_clear_all(self, msg: Any, now: float) -> list[Any]:
        sender, mtype = src_of(msg), mission_type_of(msg)
        up = self._upload
        if up is not None and up.sender != sender:
            return [mission_ack(sender, MAV_MISSION_DENIED, mtype)]
        if mtype in (MAV_MISSION_TYPE_MISSION, MAV_MISSION_TYPE_ALL):
            self._upload = None
            self._clear()
        return [mission_ack(sender, MAV_MISSION_ACCEPTED, mtype)]

    def _clear(self) -> None:
        self.items = ()
        self.current_seq = 0
        self._events.append(MissionCleared())

    def _on_set_current(self, msg: Any, now: float) -> list[Any]:
        if not self.set_current(int(msg.seq)):
            return self._ignore("set current to an item that does not exist")
        return [self.mission_current_msg()]

    # --- bookkeeping

    def _count_ignored(self, reason: str) -> None:
        self.ignored += 1
        self.ignored_reasons[reason] += 1

    def _ignore(self, reason: str) -> list[Any]:
        self._count_ignored(reason)
        return []
