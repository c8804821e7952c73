"""Mission protocol, both sides, through a lossy in-memory link on a fake clock."""
from __future__ import annotations

import pytest

from gcs.protocol.mission import (
    DIALECT,
    UPLOAD_CANCEL_S,
    ClearCompleted,
    CurrentSet,
    DownloadCompleted,
    MissionClear,
    MissionCleared,
    MissionDownload,
    MissionItem,
    MissionServer,
    MissionSetCurrent,
    MissionUpload,
    MissionUploadCancelled,
    MissionUploaded,
    SetCurrentCompleted,
    TransferTimeouts,
    UploadCompleted,
    UploadFailed,
    waypoint,
)
from tests.protocol.helpers import GCS_IDS, Pair, stamp

m = DIALECT


def mission(n: int, lat0: float = 36.3725, alt_m: float = 30.0) -> list[MissionItem]:
    return [waypoint(i, lat0 + i * 1e-4, 127.3604 + i * 2e-4, alt_m + i) for i in range(n)]


def final(events: list) -> object:
    finals = [e for e in events if type(e).__name__.endswith(("Completed", "Failed"))]
    assert len(finals) == 1, events
    return finals[0]


def from_vehicle(msg, sysid: int = 1, compid: int = 1):
    return stamp(msg, sysid, compid)


def from_gcs(msg, ids: tuple[int, int] = GCS_IDS):
    return stamp(msg, *ids)


# --- round trips


def test_upload_then_download_round_trip() -> None:
    server = MissionServer(1, 1)
    items = mission(5)
    pair = Pair(server)
    done = final(pair.run(MissionUpload(1, 1, items)))
    assert isinstance(done, UploadCompleted) and done.retries == 0
    assert server.items == tuple(items)
    assert [type(e) for e in pair.vehicle_events] == [MissionUploaded]
    got = final(pair.run(MissionDownload(1, 1)))
    assert isinstance(got, DownloadCompleted) and got.items == tuple(items)


def test_clear_and_set_current_round_trip() -> None:
    server = MissionServer(1, 1)
    pair = Pair(server)
    pair.run(MissionUpload(1, 1, mission(4)))
    done = final(pair.run(MissionSetCurrent(1, 1, 2)))
    assert isinstance(done, SetCurrentCompleted) and server.current_seq == 2
    assert isinstance(final(pair.run(MissionClear(1, 1))), ClearCompleted)
    assert server.items == ()
    kinds = [type(e) for e in pair.vehicle_events]
    assert kinds == [MissionUploaded, CurrentSet, MissionCleared]


def test_empty_upload_clears_mission() -> None:
    server = MissionServer(1, 1)
    pair = Pair(server)
    pair.run(MissionUpload(1, 1, mission(3)))
    assert isinstance(final(pair.run(MissionUpload(1, 1, []))), UploadCompleted)
    assert server.items == ()
    assert isinstance(final(pair.run(MissionDownload(1, 1))), DownloadCompleted)


# --- loss


@pytest.mark.parametrize("loss", [0.0, 0.1, 0.3, 0.5])
@pytest.mark.parametrize("seed", [1, 2, 3])
def test_upload_under_loss_succeeds_or_fails_cleanly(loss: float, seed: int) -> None:
    old = mission(2, lat0=10.0)
    new = mission(8)
    server = MissionServer(1, 1)
    server.items = tuple(old)
    pair = Pair(server, loss_up=loss, loss_down=loss, seed=seed, latency_s=0.02)
    timeouts = TransferTimeouts.from_link(rtt_s=0.04, loss=loss)
    done = final(pair.run(MissionUpload(1, 1, new, timeouts=timeouts)))
    if isinstance(done, UploadCompleted):
        assert server.items == tuple(new)
        if pair.up.dropped > 0:  # every lost COUNT or item costs a resend or a re-request
            assert done.retries > 0
    else:
        assert isinstance(done, UploadFailed) and done.reason
        assert server.items in (tuple(old), tuple(new))
    if loss <= 0.1:
        assert isinstance(done, UploadCompleted), done


@pytest.mark.parametrize("loss", [0.1, 0.3])
@pytest.mark.parametrize("seed", [4, 5])
def test_download_under_loss(loss: float, seed: int) -> None:
    server = MissionServer(1, 1)
    server.items = tuple(mission(6))
    pair = Pair(server, loss_up=loss, loss_down=loss, seed=seed)
    done = final(pair.run(MissionDownload(1, 1, timeouts=TransferTimeouts.from_link(0.02, loss))))
    assert isinstance(done, DownloadCompleted) and done.items == server.items
    assert done.retries > 0 or pair.up.dropped + pair.down.dropped == 0


def test_retries_counted_when_items_are_lost() -> None:
    server = MissionServer(1, 1)
    pair = Pair(server, loss_up=0.3, seed=11)
    done = final(pair.run(MissionUpload(1, 1, mission(10), timeouts=TransferTimeouts.from_link(0.02, 0.3))))
    assert isinstance(done, UploadCompleted)
    assert pair.up.dropped > 0 and done.retries > 0
    # Each lost COUNT or item costs one item timeout (the GCS resends it), not the
    # vehicle's 1 s re-request; a lost item or ACK may cost a restart, still bounded.
    assert done.elapsed_s <= 0.3 * pair.up.dropped + 0.2


def test_lost_item_is_resent_after_the_item_timeout() -> None:
    up = MissionUpload(1, 1, mission(3), timeouts=TransferTimeouts(item_timeout_s=0.25, max_retries=3))
    assert [o.get_type() for o in up.start(0.0)] == ["MISSION_COUNT"]
    assert [o.seq for o in up.handle_message(from_vehicle(m.MAVLink_mission_request_int_message(255, 190, 0)), 0.01)] == [0]
    assert up.next_timer() == pytest.approx(0.26)  # one item timeout, not the vehicle's 1 s
    assert [(o.get_type(), o.seq) for o in up.handle_timer(0.26)] == [("MISSION_ITEM_INT", 0)]
    # The vehicle re-requests item 0 anyway: answered again, and no resend right after.
    again = up.handle_message(from_vehicle(m.MAVLink_mission_request_int_message(255, 190, 0)), 0.3)
    assert [o.seq for o in again] == [0] and up.next_timer() == pytest.approx(0.55)
    # It had item 0 after all (its request for 1 was lost): INVALID_SEQUENCE changes nothing.
    assert up.handle_message(from_vehicle(_ack(m.MAV_MISSION_INVALID_SEQUENCE)), 0.31) == [] and not up.done
    assert [o.seq for o in up.handle_message(from_vehicle(m.MAVLink_mission_request_int_message(255, 190, 1)), 0.4)] == [1]
    assert up.retries == 2 and up.restarts == 0


class _DropFirst:
    """Wraps a pair's link: drops the first message of type ``kind`` it is given."""

    def __init__(self, link, kind: str) -> None:
        self.link, self.kind, self.dropped = link, kind, 0
        self._send = link.send
        link.send = self.send

    def send(self, msgs, now: float) -> None:
        keep = []
        for msg in msgs:
            if not self.dropped and msg.get_type() == self.kind:
                self.dropped = 1
                continue
            keep.append(msg)
        self._send(keep, now)


def test_lost_final_ack_is_never_assumed_the_upload_runs_again() -> None:
    server = MissionServer(1, 1)
    items = mission(4)
    pair = Pair(server)
    lost = _DropFirst(pair.down, "MISSION_ACK")
    up = MissionUpload(1, 1, items, timeouts=TransferTimeouts(item_timeout_s=0.25))
    done = final(pair.run(up))
    assert lost.dropped == 1 and isinstance(done, UploadCompleted)
    # The resent last item met a vehicle that was no longer receiving: MAV_MISSION_ERROR
    # (ArduPilot), then a new COUNT, all items again, and this time the ACCEPTED arrived.
    assert pair.up.log.count("MISSION_COUNT") == 2 and up.restarts == 1
    assert pair.down.log.count("MISSION_ACK") == 2  # ERROR, then ACCEPTED (the first was lost)
    # the resent last item is a duplicate of the upload just done, not hostile input (issue 18)
    assert server.duplicates == 1 and server.ignored_reasons["item outside an upload"] == 0
    assert server.items == tuple(items)
    assert [type(e) for e in pair.vehicle_events] == [MissionUploaded, MissionUploaded]


def test_vehicle_gone_mid_upload_starts_over_then_fails_in_bounded_time() -> None:
    t = TransferTimeouts(item_timeout_s=0.25, max_retries=4, vehicle_cancel_s=8.0, max_restarts=2)
    up = MissionUpload(1, 1, mission(3), timeouts=t)
    sent = up.start(0.0) + up.handle_message(from_vehicle(m.MAVLink_mission_request_int_message(255, 190, 0)), 0.0)
    now = 0.0
    while (due := up.next_timer()) is not None:
        now = due
        sent += up.handle_timer(now)
    done = final(up.poll_events())
    assert isinstance(done, UploadFailed) and done.result is None and "4 retries" in done.reason
    kinds = [o.get_type() for o in sent]
    # Item 0 resent every 0.25 s for as long as the vehicle itself would wait for it (8 s),
    # then a new COUNT, resent 4 times to no answer: failed after 8 + 5 x 0.25 s.
    assert kinds[:2] == ["MISSION_COUNT", "MISSION_ITEM_INT"] and kinds.count("MISSION_ITEM_INT") == 1 + 31
    assert kinds[-5:] == ["MISSION_COUNT"] * 5 and kinds.count("MISSION_COUNT") == 6 and up.restarts == 1
    assert now == pytest.approx(8.0 + 5 * 0.25)


def test_refusal_during_upload_fails_but_cancelled_starts_over() -> None:
    up = _upload_started(2)
    up.handle_message(from_vehicle(m.MAVLink_mission_request_int_message(255, 190, 0)), 0.1)
    out = up.handle_message(from_vehicle(_ack(m.MAV_MISSION_OPERATION_CANCELLED)), 0.2)
    assert [o.get_type() for o in out] == ["MISSION_COUNT"] and not up.done and up.restarts == 1
    up.handle_message(from_vehicle(_ack(m.MAV_MISSION_DENIED)), 0.3)
    done = final(up.poll_events())
    assert isinstance(done, UploadFailed) and done.result == m.MAV_MISSION_DENIED


# --- MAVSDK-style edge cases (the GCS side)


def test_count_resent_when_first_count_is_lost() -> None:
    server = MissionServer(1, 1)
    pair = Pair(server)
    pair.up.drop_first = 1
    done = final(pair.run(MissionUpload(1, 1, mission(3))))
    assert isinstance(done, UploadCompleted) and done.retries == 1
    assert pair.up.log[:2] == ["MISSION_COUNT", "MISSION_COUNT"]


def test_gives_up_after_retries_against_a_silent_vehicle() -> None:
    up = MissionUpload(1, 1, mission(3), timeouts=TransferTimeouts(item_timeout_s=0.5, max_retries=3))
    sent = up.start(0.0)
    now = 0.0
    while (t := up.next_timer()) is not None:
        now = t
        sent += up.handle_timer(now)
    done = final(up.poll_events())
    assert isinstance(done, UploadFailed) and done.result is None
    assert [s.get_type() for s in sent] == ["MISSION_COUNT"] * 4
    assert now == pytest.approx(2.0)
    assert up.handle_timer(now + 10) == [] and up.poll_events() == []


def _upload_started(n: int = 3) -> MissionUpload:
    up = MissionUpload(1, 1, mission(n))
    up.start(0.0)
    return up


def _ack(result: int, mission_type: int = 0, target: tuple[int, int] = GCS_IDS):
    return m.MAVLink_mission_ack_message(target[0], target[1], result, mission_type)


def test_ack_too_early_is_not_success() -> None:
    up = _upload_started()
    assert up.handle_message(from_vehicle(_ack(m.MAV_MISSION_ACCEPTED)), 0.1) == []
    out = up.handle_message(from_vehicle(m.MAVLink_mission_request_int_message(255, 190, 0)), 0.2)
    assert up.handle_message(from_vehicle(_ack(m.MAV_MISSION_ACCEPTED)), 0.3) == []
    assert up.poll_events() == [] and not up.done and up.ignored == 2
    assert out[0].get_type() == "MISSION_ITEM_INT" and out[0].seq == 0


def test_ack_from_another_system_or_mission_type_is_not_success() -> None:
    up = _upload_started(1)
    up.handle_message(from_vehicle(m.MAVLink_mission_request_int_message(255, 190, 0)), 0.1)
    up.handle_message(from_vehicle(_ack(m.MAV_MISSION_ACCEPTED), sysid=2), 0.2)
    up.handle_message(from_vehicle(_ack(m.MAV_MISSION_ACCEPTED, mission_type=1)), 0.2)
    up.handle_message(from_vehicle(_ack(m.MAV_MISSION_ACCEPTED, target=(254, 190))), 0.2)
    up.handle_message(from_vehicle(_ack(m.MAV_MISSION_DENIED), sysid=2), 0.2)
    assert not up.done and up.ignored == 4
    up.handle_message(from_vehicle(_ack(m.MAV_MISSION_ACCEPTED)), 0.3)
    assert isinstance(final(up.poll_events()), UploadCompleted)


def test_each_request_answered_once_and_invalid_sequence_recovers() -> None:
    up = _upload_started(3)
    req = from_vehicle(m.MAVLink_mission_request_int_message(255, 190, 1))
    assert len(up.handle_message(req, 0.1)) == 1
    assert up.handle_message(from_vehicle(_ack(m.MAV_MISSION_INVALID_SEQUENCE)), 0.2) == []
    assert not up.done
    legacy = from_vehicle(m.MAVLink_mission_request_message(255, 190, 2))
    assert [o.seq for o in up.handle_message(legacy, 0.3)] == [2]
    # Silence while items are outstanding: the item last sent is resent (mavlink.io
    # "Timeouts and retries"), never one the vehicle has not asked for.
    again = up.handle_timer(up.next_timer() or 0.0)
    assert [(o.get_type(), o.seq) for o in again] == [("MISSION_ITEM_INT", 2)]


def test_refusal_ack_fails_with_result() -> None:
    up = _upload_started()
    up.handle_message(from_vehicle(_ack(m.MAV_MISSION_NO_SPACE)), 0.1)
    done = final(up.poll_events())
    assert isinstance(done, UploadFailed) and done.result == m.MAV_MISSION_NO_SPACE
    assert "NO_SPACE" in done.reason


def test_random_messages_are_ignored() -> None:
    up = _upload_started()
    junk = [
        m.MAVLink_heartbeat_message(2, 3, 0, 0, 4, 3),
        m.MAVLink_mission_request_int_message(255, 190, 99),
        m.MAVLink_mission_count_message(255, 190, 4),
        m.MAVLink_command_ack_message(16, 0),
    ]
    for msg in junk:
        assert up.handle_message(from_vehicle(msg), 0.1) == []
    assert not up.done and up.poll_events() == []


def test_items_must_be_numbered() -> None:
    with pytest.raises(ValueError, match="seq"):
        MissionUpload(1, 1, [waypoint(1, 0.0, 0.0, 10.0)])


# --- the vehicle side


def _count(n: int, ids: tuple[int, int] = GCS_IDS, target: tuple[int, int] = (1, 1)):
    return from_gcs(m.MAVLink_mission_count_message(target[0], target[1], n, 0), ids)


def _item(it: MissionItem, ids: tuple[int, int] = GCS_IDS):
    return from_gcs(it.to_msg(1, 1), ids)


def test_second_uploader_is_denied() -> None:
    server = MissionServer(1, 1)
    first = server.handle_message(_count(2), 0.0)
    assert first[0].get_type() == "MISSION_REQUEST_INT" and first[0].target_system == 255
    other = server.handle_message(_count(2, ids=(250, 1)), 0.1)
    assert other[0].get_type() == "MISSION_ACK" and other[0].type == m.MAV_MISSION_DENIED
    assert (other[0].target_system, other[0].target_component) == (250, 1)
    items = mission(2)
    assert server.handle_message(_item(items[0], ids=(250, 1)), 0.2) == []
    server.handle_message(_item(items[0]), 0.3)
    ack = server.handle_message(_item(items[1]), 0.4)
    assert ack[0].type == m.MAV_MISSION_ACCEPTED and server.items == tuple(items)


def test_partial_upload_keeps_old_mission_and_cancels_after_8_s() -> None:
    server = MissionServer(1, 1)
    old = tuple(mission(2, lat0=10.0))
    server.items = old
    server.handle_message(_count(3), 0.0)
    server.handle_message(_item(mission(3)[0]), 0.1)
    rerequests = []
    while server.receiving:
        t = server.next_timer()
        assert t is not None
        rerequests += server.handle_timer(t)
    assert server.items == old
    assert [r.seq for r in rerequests[:-1]] == [1] * (len(rerequests) - 1)
    assert len(rerequests) - 1 == pytest.approx(UPLOAD_CANCEL_S, abs=1)
    assert rerequests[-1].type == m.MAV_MISSION_OPERATION_CANCELLED
    assert isinstance(server.poll_events()[-1], MissionUploadCancelled)


def test_item_when_not_receiving_gets_mission_error() -> None:
    # ArduPilot's GCS_MAVLINK::handle_mission_item: MAV_MISSION_ERROR when no upload runs
    # (what a GCS hears when it resends its last item after the ACCEPTED was lost).
    server = MissionServer(1, 1)
    items = mission(1)
    server.handle_message(_count(1), 0.0)
    assert server.handle_message(_item(items[0]), 0.1)[0].type == m.MAV_MISSION_ACCEPTED
    reply = server.handle_message(_item(items[0]), 0.2)
    assert reply[0].get_type() == "MISSION_ACK" and reply[0].type == m.MAV_MISSION_ERROR
    assert (reply[0].target_system, reply[0].target_component) == GCS_IDS
    assert server.items == tuple(items) and not server.receiving


def test_out_of_order_item_gets_invalid_sequence() -> None:
    server = MissionServer(1, 1)
    server.handle_message(_count(3), 0.0)
    reply = server.handle_message(_item(mission(3)[2]), 0.1)
    assert reply[0].type == m.MAV_MISSION_INVALID_SEQUENCE and server.receiving
    assert server.ignored == 1


def test_server_takes_only_messages_addressed_to_it() -> None:
    server = MissionServer(3, 1)
    assert server.handle_message(_count(2, target=(1, 1)), 0.0) == []
    assert server.handle_message(_count(2, target=(3, 5)), 0.0) == []
    assert server.ignored == 2 and not server.receiving
    assert server.handle_message(_count(2, target=(3, 0)), 0.0)[0].seq == 0


def test_legacy_item_and_request_are_understood() -> None:
    server = MissionServer(1, 1)
    items = mission(2)
    server.handle_message(_count(2), 0.0)
    for it in items:
        server.handle_message(from_gcs(it.to_legacy_msg(1, 1)), 0.1)
    # MISSION_ITEM carries lat/lon as float32: about 0.4 m of rounding at this latitude.
    assert [abs(a.x - b.x) <= 50 for a, b in zip(server.items, items)] == [True, True]
    reply = server.handle_message(from_gcs(m.MAVLink_mission_request_message(1, 1, 1)), 0.2)
    assert reply[0].get_type() == "MISSION_ITEM"
    assert reply[0].x == pytest.approx(items[1].lat, abs=1e-6)


def test_fence_list_is_empty_and_unknown_frame_is_refused() -> None:
    server = MissionServer(1, 1)
    reply = server.handle_message(from_gcs(m.MAVLink_mission_request_list_message(1, 1, 1)), 0.0)
    assert reply[0].count == 0 and reply[0].mission_type == 1
    server.handle_message(_count(1), 0.0)
    bad = MissionItem(0, 99, 16, 0, 1, 0, 0, 0, 0, 0, 0, 10.0)
    assert server.handle_message(_item(bad), 0.1)[0].type == m.MAV_MISSION_UNSUPPORTED_FRAME
    assert server.items == () and not server.receiving


def test_gcs_ack_cancels_its_own_upload() -> None:
    server = MissionServer(1, 1)
    server.handle_message(_count(3), 0.0)
    server.handle_message(from_gcs(m.MAVLink_mission_ack_message(1, 1, m.MAV_MISSION_OPERATION_CANCELLED)), 0.1)
    assert not server.receiving and server.next_timer() is None


def test_timeouts_from_link_stay_inside_the_spec_range() -> None:
    fast = TransferTimeouts.from_link(rtt_s=0.001, loss=0.0)
    slow = TransferTimeouts.from_link(rtt_s=2.0, loss=0.1)
    bad = TransferTimeouts.from_link(rtt_s=float("nan"), loss=float("nan"))
    assert (fast.item_timeout_s, fast.max_retries) == (0.25, 5)
    assert slow.item_timeout_s == 1.5
    assert TransferTimeouts.from_link(0.1, 0.3).item_timeout_s == pytest.approx(0.35)
    retries = [TransferTimeouts.from_link(0.05, p).max_retries for p in (0.0, 0.2, 0.4, 0.6, 1.0)]
    assert retries == sorted(retries) and retries[0] == 5 and retries[-1] == 20
    assert (bad.item_timeout_s, bad.max_retries) == (1.5, 20)


# --- MISSION_SET_CURRENT against the streamed MISSION_CURRENT (issue 13, suspected)


def _set_current_with_rtt(rtt_s: float, mission_id: int = 0) -> MissionSetCurrent:
    from gcs.protocol.rtt import RttEstimator
    rtt = RttEstimator()
    rtt.sample(rtt_s)
    t = MissionSetCurrent(1, 1, 3, *GCS_IDS, timeouts=TransferTimeouts(rtt=rtt), mission_id=mission_id)
    t.start(0.0)
    return t


def _current(seq: int, **extra):
    msg = from_vehicle(m.MAVLink_mission_current_message(seq, 5, 0, 0))
    for k, v in extra.items():  # this dialect has no mission_id extension yet: as a newer one decodes it
        setattr(msg, k, v)
    return msg


def test_set_current_ignores_a_streamed_mission_current_sent_before_the_request_arrived() -> None:
    t = _set_current_with_rtt(0.2)
    t.handle_message(_current(3), 0.01)  # left the vehicle before our request reached it
    assert not t.done and t.ignored_reasons["MISSION_CURRENT sent before our request could arrive"] == 1
    t.handle_message(_current(3), 0.2)  # a round trip later: the vehicle's answer
    assert isinstance(final(t.poll_events()), SetCurrentCompleted)


def test_set_current_ignores_the_mission_current_of_another_plan() -> None:
    t = _set_current_with_rtt(0.05, mission_id=0x1234)
    t.handle_message(_current(3, mission_id=0x9999), 0.1)  # the plan flown before the upload
    assert not t.done and t.ignored_reasons["MISSION_CURRENT of another plan"] == 1
    t.handle_message(_current(3), 0.2)  # a vehicle that sends no id (0) is taken at its word
    assert isinstance(final(t.poll_events()), SetCurrentCompleted)


def test_set_current_takes_the_mission_current_of_the_expected_plan() -> None:
    t = _set_current_with_rtt(0.05, mission_id=0x1234)
    t.handle_message(_current(3, mission_id=0x1234), 0.1)
    assert isinstance(final(t.poll_events()), SetCurrentCompleted)
