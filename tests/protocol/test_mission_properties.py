"""Property tests: both mission sides fed random, stale, duplicate and out-of-order input.

Whatever arrives, nothing raises, and the vehicle's accepted mission is always either
the one it had or a complete new upload; the GCS never reports an upload accepted that
the vehicle did not accept in full.
"""
from __future__ import annotations

from hypothesis import HealthCheck, example, given, settings
from hypothesis import strategies as st

from gcs.protocol.mission import (
    DIALECT,
    MissionItem,
    MissionServer,
    MissionUpload,
    MissionUploaded,
    TransferTimeouts,
    UploadCompleted,
    waypoint,
)
from tests.protocol.helpers import GCS_IDS, Pair, stamp

m = DIALECT
SETTINGS = settings(max_examples=200, deadline=None, suppress_health_check=[HealthCheck.too_slow])
SENDERS = [GCS_IDS, GCS_IDS, GCS_IDS, (250, 1), (1, 1)]
TARGETS = [(1, 1), (1, 1), (1, 0), (2, 1)]


def marked_item(seq: int, sender: tuple[int, int]) -> MissionItem:
    """An item whose param3 says who sent it and alt says its seq, to check the result."""
    wp = waypoint(seq, 36.0 + seq * 1e-4, 127.0, float(seq))
    return MissionItem(**{**wp.__dict__, "param3": float(sender[0])})


ops = st.one_of(
    st.tuples(st.just("count"), st.sampled_from(SENDERS), st.sampled_from(TARGETS), st.integers(0, 4), st.sampled_from([0, 0, 1])),
    st.tuples(st.just("item"), st.sampled_from(SENDERS), st.sampled_from(TARGETS), st.integers(0, 5), st.sampled_from([0, 0, 2])),
    st.tuples(st.just("legacy"), st.sampled_from(SENDERS), st.sampled_from(TARGETS), st.integers(0, 5), st.just(0)),
    st.tuples(st.just("ack"), st.sampled_from(SENDERS), st.sampled_from(TARGETS), st.integers(0, 16), st.just(0)),
    st.tuples(st.just("clear"), st.sampled_from(SENDERS), st.sampled_from(TARGETS), st.just(0), st.sampled_from([0, 255, 1])),
    st.tuples(st.just("list"), st.sampled_from(SENDERS), st.sampled_from(TARGETS), st.just(0), st.sampled_from([0, 1, 2, 7])),
    st.tuples(st.just("request"), st.sampled_from(SENDERS), st.sampled_from(TARGETS), st.integers(-1, 6), st.just(0)),
    st.tuples(st.just("current"), st.sampled_from(SENDERS), st.sampled_from(TARGETS), st.integers(0, 6), st.just(0)),
    st.tuples(st.just("wait"), st.just(GCS_IDS), st.just((1, 1)), st.integers(0, 9000), st.just(0)),
    # The next item in order for that sender, so that uploads get somewhere.
    st.tuples(st.just("next"), st.sampled_from(SENDERS), st.just((1, 1)), st.just(0), st.just(0)),
)
# Weight the moves that make an upload progress, so scripts reach the interesting states.
ops = st.one_of(ops, ops.filter(lambda op: op[0] in ("count", "next", "wait")))


def build(op: tuple) -> object | None:
    kind, sender, (ts, tc), n, mtype = op
    if kind == "count":
        return m.MAVLink_mission_count_message(ts, tc, n, mtype)
    if kind == "item":
        it = marked_item(n, sender)
        return MissionItem(**{**it.__dict__, "mission_type": mtype}).to_msg(ts, tc)
    if kind == "legacy":
        return marked_item(n, sender).to_legacy_msg(ts, tc)
    if kind == "ack":
        return m.MAVLink_mission_ack_message(ts, tc, n, mtype)
    if kind == "clear":
        return m.MAVLink_mission_clear_all_message(ts, tc, mtype)
    if kind == "list":
        return m.MAVLink_mission_request_list_message(ts, tc, mtype)
    if kind == "request":
        return m.MAVLink_mission_request_int_message(ts, tc, max(n, 0), 0)
    if kind == "current":
        return m.MAVLink_mission_set_current_message(ts, tc, n)
    return None


def is_complete_upload(items: tuple[MissionItem, ...]) -> bool:
    """Contiguous seqs from one sender (the alt and param3 markers agree)."""
    senders = {it.param3 for it in items}
    return [it.seq for it in items] == list(range(len(items))) and len(senders) <= 1 and all(
        it.z == float(it.seq) for it in items
    )


@SETTINGS
@given(st.lists(ops, max_size=40))
@example([("count", GCS_IDS, (1, 1), 3, 0), ("next", GCS_IDS, (1, 1), 0, 0), ("wait", GCS_IDS, (1, 1), 9000, 0)])
@example([("count", GCS_IDS, (1, 1), 2, 0), ("next", GCS_IDS, (1, 1), 0, 0), ("ack", GCS_IDS, (1, 1), 15, 0)])
def test_server_mission_is_old_or_complete_new(script: list[tuple]) -> None:
    server = MissionServer(1, 1)
    old = tuple(marked_item(i, (9, 9)) for i in range(2))
    server.items = old
    now, seen = 0.0, {old, ()}
    next_seq: dict[tuple[int, int], int] = {}
    for op in script:
        if op[0] == "count":
            next_seq[op[1]] = 0
        if op[0] == "next":
            seq = next_seq.get(op[1], 0)
            next_seq[op[1]] = seq + 1
            op = ("item", op[1], op[2], seq, 0)
        if op[0] == "wait":
            now += op[3] / 1000.0
            if (t := server.next_timer()) is not None and t <= now:
                server.handle_timer(now)
        else:
            msg = stamp(build(op), *op[1])
            for out in server.handle_message(msg, now):
                # Replies go back to the sender (MISSION_CURRENT is a broadcast).
                assert getattr(out, "target_system", op[1][0]) == op[1][0]
        for ev in server.poll_events():
            if isinstance(ev, MissionUploaded):
                assert ev.items == server.items and is_complete_upload(ev.items)
                seen.add(ev.items)
        assert server.items in seen or server.items == ()
        assert 0 <= server.current_seq < max(1, len(server.items))


vehicle_ops = st.one_of(
    st.tuples(st.just("request"), st.sampled_from([(1, 1), (1, 1), (2, 1)]), st.integers(-1, 4), st.sampled_from([0, 0, 1])),
    st.tuples(st.just("legacy_request"), st.just((1, 1)), st.integers(0, 4), st.just(0)),
    st.tuples(st.just("ack"), st.sampled_from([(1, 1), (1, 1), (2, 1)]), st.sampled_from([0, 0, 0, 13, 14, 15, 1, 4]), st.sampled_from([0, 0, 1])),
    st.tuples(st.just("noise"), st.just((1, 1)), st.integers(0, 3), st.just(0)),
    st.tuples(st.just("wait"), st.just((1, 1)), st.integers(0, 3000), st.just(0)),
)


@SETTINGS
@given(st.lists(vehicle_ops, max_size=40))
def test_upload_completes_only_after_accepted_for_every_item(script: list[tuple]) -> None:
    items = [waypoint(i, 36.0, 127.0, 10.0) for i in range(3)]
    up = MissionUpload(1, 1, items, timeouts=TransferTimeouts(item_timeout_s=0.5, max_retries=3))
    up.start(0.0)
    now, asked, finals = 0.0, set(), []
    for kind, src, n, mtype in script:
        if kind == "wait":
            now += n / 1000.0
            if (t := up.next_timer()) is not None and t <= now:
                sent = up.handle_timer(now)
                if any(o.get_type() == "MISSION_COUNT" for o in sent):
                    asked.clear()
                # a timer may offer the next item to a vehicle whose request was lost: sent too
                asked |= {o.seq for o in sent if o.get_type() == "MISSION_ITEM_INT"}
        else:
            if kind == "request":
                msg = m.MAVLink_mission_request_int_message(*GCS_IDS, max(n, 0), mtype)
            elif kind == "legacy_request":
                msg = m.MAVLink_mission_request_message(*GCS_IDS, n)
            elif kind == "ack":
                msg = m.MAVLink_mission_ack_message(*GCS_IDS, n, mtype)
            else:
                msg = [m.MAVLink_heartbeat_message(1, 3, 0, 0, 4, 3), m.MAVLink_mission_count_message(*GCS_IDS, 2),
                       m.MAVLink_mission_item_int_message(*GCS_IDS, 0, 0, 16, 0, 1, 0, 0, 0, 0, 0, 0, 0),
                       m.MAVLink_mission_current_message(1)][n]
            replies = up.handle_message(stamp(msg, *src), now)
            for r in replies:
                assert (r.target_system, r.target_component) == (1, 1)
                if r.get_type() == "MISSION_COUNT":
                    # Starting over is only for a vehicle that left the upload (ERROR, CANCELLED).
                    assert kind == "ack" and n in (1, 15) and src == (1, 1) and mtype == 0
                    asked.clear()
                else:
                    assert r.get_type() == "MISSION_ITEM_INT"
                    asked.add(r.seq)
            accepted_now = kind == "ack" and n == 0 and src == (1, 1) and mtype == 0
        events = up.poll_events()
        finals += events
        for ev in events:
            if isinstance(ev, UploadCompleted):
                assert accepted_now and asked == {0, 1, 2}
    assert len(finals) <= 1


@SETTINGS
@given(
    seed=st.integers(0, 2**16), loss=st.sampled_from([0.0, 0.2, 0.4, 0.6]),
    duplicate=st.sampled_from([0.0, 0.2]), jitter_s=st.sampled_from([0.0, 0.05, 0.3]), n=st.integers(0, 6),
)
def test_lossy_pair_never_disagrees(seed: int, loss: float, duplicate: float, jitter_s: float, n: int) -> None:
    server = MissionServer(1, 1)
    old = tuple(waypoint(i, 10.0, 10.0, 5.0) for i in range(2))
    server.items = old
    new = [waypoint(i, 36.0 + i * 1e-4, 127.0, 30.0) for i in range(n)]
    pair = Pair(server, loss_up=loss, loss_down=loss, seed=seed, jitter_s=jitter_s, duplicate=duplicate)
    events = pair.run(MissionUpload(1, 1, new, timeouts=TransferTimeouts.from_link(0.05, loss)), limit_s=200)
    assert len(events) == 1
    if isinstance(events[0], UploadCompleted):
        assert server.items == tuple(new)
    else:
        assert server.items in (old, tuple(new))


# One in-flight message each way may be delivered, delivered twice (a duplicate), held
# back behind the next one (reordered) or dropped; either side's timer may fire early.
NET_MOVES = ["up"] * 4 + ["down"] * 4 + ["up2", "up_drop", "up_swap", "down2", "down_drop", "down_swap",
                                       "gcs_timer", "vehicle_timer"]
net_ops = st.lists(st.sampled_from(NET_MOVES), max_size=80)


def _take(queue: list, op: str) -> list:
    """The messages ``op`` delivers from the head of ``queue`` (removing what it uses)."""
    if not queue:
        return []
    if op.endswith("_swap") and len(queue) > 1:
        queue[0], queue[1] = queue[1], queue[0]
        return []
    head = queue.pop(0)
    if op.endswith("_drop"):
        return []
    return [head, head] if op.endswith("2") else [head]


@SETTINGS
@given(net_ops, st.integers(1, 4))
@example(["up", "down", "up", "down_drop", "gcs_timer", "up", "down", "up", "down", "up", "down"], 2)
@example(["up", "down", "up", "down", "up", "down_drop", "gcs_timer", "up", "down", "gcs_timer", "up", "down"], 2)
# The last item lost, the vehicle's re-requests and its CANCELLED lost: the resent item
# then meets a vehicle that is not receiving (MAV_MISSION_ERROR), which is not success.
@example(["up", "down", "up", "down", "up_drop"] + ["vehicle_timer"] * 9 + ["down_drop"] * 9
         + ["gcs_timer", "up", "down"], 2)
# The COUNT resent while the vehicle's first request was on its way: ArduPilot restarts on the
# second COUNT and asks for item 0 again after asking for 1 (found by this test, session 11: the
# GCS held that request back as a duplicate and pushed items 2 and 3 on the INVALID_SEQUENCEs).
@example(["up", "gcs_timer", "down", "down", "up_swap"], 4)
def test_resent_items_and_repeated_requests_never_corrupt_a_mission(script: list[str], n: int) -> None:
    """The GCS resends its last item on a timeout and answers repeated requests again;
    whatever the network does with those copies, the vehicle keeps its old mission or
    takes the whole new one, the GCS only ever sends an item the vehicle asked for since
    its last COUNT, the one right after the last asked for (offered when a second silent
    timeout says its request may be lost), or one right after an item the vehicle holds
    (pushed on ArduPilot's INVALID_SEQUENCE), and it reports success only when the vehicle
    has the new mission."""
    server = MissionServer(1, 1)
    old = tuple(marked_item(i, (9, 9)) for i in range(3))
    server.items = old
    new = [marked_item(i, GCS_IDS) for i in range(n)]
    up = MissionUpload(1, 1, new, timeouts=TransferTimeouts(item_timeout_s=0.25, max_retries=3, vehicle_cancel_s=8.0))
    now, to_vehicle, to_gcs, asked = 0.0, [stamp(msg, *GCS_IDS) for msg in up.start(0.0)], [], set()
    finals: list = []

    def held() -> int:
        """The highest item of the new mission the vehicle holds now (-1: none)."""
        if server.receiving and server._upload is not None and server._upload.count == n:
            return server._upload.next_seq - 1
        return n - 1 if server.items == tuple(new) else -1

    def from_gcs(msgs: list) -> None:
        for msg in msgs:
            if msg.get_type() == "MISSION_COUNT":
                asked.clear()
            elif msg.get_type() == "MISSION_ITEM_INT":
                # asked for; or offered as the one after the last asked for; or pushed
                # after an item the vehicle holds: never an item further ahead
                ok = msg.seq in asked or (asked and msg.seq == max(asked) + 1) or msg.seq <= held() + 1
                assert ok, (msg.seq, asked, held())
            to_vehicle.append(stamp(msg, *GCS_IDS))

    # The script, then a clean link (every message delivered, timers when it is quiet).
    for k in range(len(script) + 400):
        if k < len(script):
            op = script[k]
        elif up.done and not to_vehicle and not to_gcs:
            break
        else:
            op = "up" if to_vehicle else "down" if to_gcs else "gcs_timer"
            vt, gt = server.next_timer(), up.next_timer()
            if op == "gcs_timer" and vt is not None and (gt is None or vt < gt):
                op = "vehicle_timer"
        now += 0.01
        if op.startswith("up"):
            for msg in _take(to_vehicle, op):
                to_gcs += [stamp(r, 1, 1) for r in server.handle_message(msg, now)]
        elif op.startswith("down"):
            for msg in _take(to_gcs, op):
                if msg.get_type().startswith("MISSION_REQUEST"):
                    asked.add(msg.seq)
                from_gcs(up.handle_message(msg, now))
        elif op == "gcs_timer" and (t := up.next_timer()) is not None:
            now = max(now, t)
            from_gcs(up.handle_timer(now))
        elif op == "vehicle_timer" and (t := server.next_timer()) is not None:
            now = max(now, t)
            to_gcs += [stamp(r, 1, 1) for r in server.handle_timer(now)]
        assert server.items in (old, tuple(new))
        for ev in up.poll_events():
            finals.append(ev)
            if isinstance(ev, UploadCompleted):
                assert server.items == tuple(new)
    assert len(finals) == 1  # the clean tail always ends the transfer, one way or the other
