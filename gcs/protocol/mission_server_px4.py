"""The vehicle side of the mission protocol with PX4's rules, as a sans-IO state machine.

Rules for this module: ``Px4MissionServer`` is ``MissionServer`` (same entry points, same
events, nothing raises) where PX4's ``src/modules/mavlink/mavlink_mission.cpp``
(``MavlinkMissionManager``) differs from ArduPilot; docs/sources/mission-protocol.md has
the source lines, docs/MAVLINK.md the summary. One state at a time: idle, receiving an
upload (GETLIST) or sending a download (SENDLIST).

- An item out of sequence, or from another sender, is ignored without an ACK (ArduPilot:
  INVALID_SEQUENCE); it still counts as heard from the partner.
- A repeat of the last item after an upload completed is answered ACCEPTED again (the
  GCS lost the ACK); any other item while idle gets MAV_MISSION_ERROR.
- MISSION_COUNT repeated by the partner before any item re-requests item 0 (the count is
  not changed); after items it gets MAV_MISSION_ERROR and the upload goes on. A COUNT from
  anyone else while busy gets MAV_MISSION_ERROR (ArduPilot: DENIED).
- Timers: the awaited item is re-requested 250 ms after the last request sent; after 5 s
  with nothing heard from the partner the transfer is dropped silently (no ACK).
- Downloads keep state: only the next item or the one just sent again may be requested;
  any other request ends the download with MAV_MISSION_ERROR. A download request while
  receiving is ignored; a MISSION_ACK from the partner ends the download.
"""
from __future__ import annotations

from dataclasses import dataclass
from typing import Any

from gcs.protocol.mission_server import MissionServer, _Receiving
from gcs.protocol.mission_types import (
    DIALECT,
    MAV_MISSION_ACCEPTED,
    MAV_MISSION_ERROR,
    MAV_MISSION_OPERATION_CANCELLED,
    MAV_MISSION_TYPE_FENCE,
    MAV_MISSION_TYPE_MISSION,
    MAV_MISSION_TYPE_RALLY,
    MissionItem,
    mission_ack,
    mission_type_of,
    src_of,
)

# PX4 mavlink_mission.h: MAVLINK_MISSION_RETRY_TIMEOUT_DEFAULT (250000 us) and
# MAVLINK_MISSION_PROTOCOL_TIMEOUT_DEFAULT (5000000 us).
PX4_RETRY_S = 0.25
PX4_TIMEOUT_S = 5.0


@dataclass
class _Sending:
    """A download in progress to one GCS: ``seq`` is the next item it may ask for."""

    partner: tuple[int, int]
    count: int
    mission_type: int
    last_receive_at: float
    seq: int = 0


class Px4MissionServer(MissionServer):
    """``MissionServer`` with PX4's answers and timers (see the module's header)."""

    autopilot = "px4"

    def __init__(self, system_id: int, component_id: int, **kwargs: Any) -> None:
        super().__init__(system_id, component_id, **kwargs)
        self._sending: _Sending | None = None
        self._last_upload: tuple[tuple[int, int], int, int] | None = None  # (partner, count, type)

    # --- timers

    def next_timer(self) -> float | None:
        up, down = self._upload, self._sending
        if up is not None:
            return min(up.last_request_at + PX4_RETRY_S, up.last_receive_at + PX4_TIMEOUT_S)
        if down is not None:
            return down.last_receive_at + PX4_TIMEOUT_S
        return None

    def handle_timer(self, now: float) -> list[Any]:
        up, down = self._upload, self._sending
        if up is not None and now >= up.last_receive_at + PX4_TIMEOUT_S:
            self._cancel("nothing heard for %.0f s" % PX4_TIMEOUT_S)  # a statustext, no ACK
            return []
        if up is not None and now >= up.last_request_at + PX4_RETRY_S:
            up.last_request_at = now
            return [self._request(up)]
        if down is not None and now >= down.last_receive_at + PX4_TIMEOUT_S:
            self._sending = None
        return []

    # --- upload

    def _on_count(self, msg: Any, now: float) -> list[Any]:
        sender, mtype, count = src_of(msg), mission_type_of(msg), int(msg.count)
        up = self._upload
        if self._sending is not None or (up is not None and up.sender != sender):
            return [mission_ack(sender, MAV_MISSION_ERROR, mtype)]  # busy
        if up is not None:
            up.last_receive_at = now
            if up.next_seq == 0:  # our request 0 was lost: ask again, the count unchanged
                up.last_request_at = now
                return [self._request(up)]
            return [mission_ack(sender, MAV_MISSION_ERROR, mtype)]  # the upload goes on
        self._last_upload = None
        return self._begin_upload(sender, mtype, count, now)

    def _on_item(self, msg: Any, now: float) -> list[Any]:
        up, sender, mtype = self._upload, src_of(msg), mission_type_of(msg)
        if up is None:
            if not self._resent_after_done(msg):
                self._count_ignored("item outside an upload")
            accepted = self._last_upload == (sender, int(msg.seq) + 1, mtype) and self._sending is None
            return [mission_ack(sender, MAV_MISSION_ACCEPTED if accepted else MAV_MISSION_ERROR, mtype)]
        if up.sender != sender:
            return self._ignore("item outside an upload from its sender")
        if mtype != up.mission_type:
            return [mission_ack(sender, MAV_MISSION_ERROR, mtype)]
        up.last_receive_at = now
        item = MissionItem.from_msg(msg)
        if item.seq != up.next_seq:  # PX4: no answer at all
            self._count_out_of_sequence(item.seq, up)
            return []
        return self._take_item(up, item, now)

    def _complete(self, up: _Receiving) -> list[Any]:
        self._last_upload = (up.sender, up.count, up.mission_type)
        return super()._complete(up)

    # --- download

    def _on_request_list(self, msg: Any, now: float) -> list[Any]:
        sender, mtype = src_of(msg), mission_type_of(msg)
        down = self._sending
        if self._upload is not None:
            return self._ignore("download request while receiving")
        if down is not None and down.partner != sender and down.seq < down.count:
            return self._ignore("download request while sending to another")
        if mtype == MAV_MISSION_TYPE_MISSION:
            count = len(self.items)
        elif mtype in (MAV_MISSION_TYPE_FENCE, MAV_MISSION_TYPE_RALLY):
            count = 0
        else:
            return self._ignore("REQUEST_LIST for an unknown mission type")
        self._last_upload = None
        self._sending = _Sending(sender, count, mtype, now) if count > 0 else None
        return [DIALECT.MAVLink_mission_count_message(sender[0], sender[1], count, mtype)]

    def _on_request(self, msg: Any, now: float) -> list[Any]:
        down, sender, seq = self._sending, src_of(msg), int(msg.seq)
        if down is None or down.partner != sender or mission_type_of(msg) != down.mission_type:
            return self._ignore("request outside a download to its sender")
        down.last_receive_at = now
        if seq == down.seq and down.seq < down.count:
            down.seq += 1
        elif seq != down.seq - 1:  # only the next item, or the one just sent again
            self._sending = None
            return [mission_ack(sender, MAV_MISSION_ERROR, down.mission_type)]
        item = self.items[seq]
        return [item.to_legacy_msg(*sender) if msg.get_type() == "MISSION_REQUEST" else item.to_msg(*sender)]

    def _on_ack(self, msg: Any, now: float) -> list[Any]:
        sender, up, down = src_of(msg), self._upload, self._sending
        if down is not None and down.partner == sender:
            self._sending = None  # the download ended, whatever the result
        elif up is not None and up.sender == sender and int(msg.type) == MAV_MISSION_OPERATION_CANCELLED:
            self._cancel("cancelled by the GCS")
        return []

    # --- clear

    def _on_clear_all(self, msg: Any, now: float) -> list[Any]:
        if self._upload is not None or self._sending is not None:
            return self._ignore("clear while busy")  # PX4: "IGN CLEAR CMD: Busy", no ACK
        self._last_upload = None
        return super()._on_clear_all(msg, now)

