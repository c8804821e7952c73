"""Uploads paced by the round-trip estimator, against ArduPilot's and PX4's rules, on a fake clock.

Karn's rule on every send, a duplicate request answered once, at most one resend in flight
(counted on the wire), the item after a lost request sent on ArduPilot's INVALID_SEQUENCE
or offered to PX4, and never a mission taken as on board without the vehicle's ACCEPTED.
"""
from __future__ import annotations

import statistics

import pytest

from gcs.protocol.mission import (
    DIALECT,
    MissionDownload,
    MissionServer,
    MissionUpload,
    TransferTimeouts,
    UploadCompleted,
    UploadFailed,
    waypoint,
)
from gcs.protocol.mission_server_px4 import PX4_TIMEOUT_S, Px4MissionServer
from gcs.protocol.rtt import RttEstimator
from tests.protocol.helpers import GCS_IDS, Pair, stamp

m = DIALECT
SERVERS = [MissionServer, Px4MissionServer]


def mission(n: int, lat0: float = 36.3725) -> list:
    return [waypoint(i, lat0 + i * 1e-4, 127.3604 + i * 2e-4, 30.0 + i) for i in range(n)]


def paced(rtt_s: float | None = 0.02, loss: float = 0.0) -> TransferTimeouts:
    est = RttEstimator() if rtt_s is None else RttEstimator.seeded(rtt_s)
    return TransferTimeouts.paced(est, loss)


def final(events: list) -> object:
    finals = [e for e in events if type(e).__name__.endswith(("Completed", "Failed"))]
    assert len(finals) == 1, events
    return finals[0]


def req(seq: int):
    return stamp(m.MAVLink_mission_request_int_message(*GCS_IDS, seq), 1, 1)


def ack(result: int):
    return stamp(m.MAVLink_mission_ack_message(*GCS_IDS, result, 0), 1, 1)


class Wire:
    """Logs what the GCS puts on the air: (time, type, seq, resend?) per message, where a
    resend is a message already sent since the last MISSION_COUNT that answered."""

    def __init__(self, pair: Pair) -> None:
        self.log: list[tuple[float, str, int, bool]] = []
        self._seen: set[tuple[str, int]] = set()
        send = pair.up.send

        def logged(msgs, now: float) -> None:
            msgs = list(msgs)
            for msg in msgs:
                key = (msg.get_type(), int(getattr(msg, "seq", -1)))
                if key[0] == "MISSION_COUNT" and key not in self._seen:
                    self._seen = set()
                self.log.append((now, key[0], key[1], key in self._seen))
                self._seen.add(key)
            send(msgs, now)

        pair.up.send = logged

    def resend_times(self) -> list[float]:
        return [t for t, _kind, _seq, again in self.log if again]


# --- Karn's rule and the estimator


def test_samples_only_from_requests_sent_once() -> None:
    est = RttEstimator()
    up = MissionUpload(1, 1, mission(3), timeouts=TransferTimeouts.paced(est, 0.0))
    up.start(0.0)
    assert up.handle_timer(1.0)[0].get_type() == "MISSION_COUNT"  # unanswered: sent again
    up.handle_message(req(0), 1.05)  # answers one of two COUNTs: no sample (Karn)
    assert est.samples == 0
    up.handle_message(req(1), 1.09)  # item 0 went once: 40 ms
    assert est.samples == 1 and est.srtt_s == pytest.approx(0.04)
    up.handle_message(req(2), 1.12)
    up.handle_message(ack(m.MAV_MISSION_ACCEPTED), 1.15)
    assert est.samples == 3 and isinstance(final(up.poll_events()), UploadCompleted)


def test_timer_follows_the_estimator_and_backs_off_past_the_grace() -> None:
    est = RttEstimator.seeded(0.1)
    up = MissionUpload(1, 1, mission(2), timeouts=TransferTimeouts.paced(est, 0.0))
    up.start(0.0)
    assert up.next_timer() == pytest.approx(est.base_rto_s)  # 0.1 + 4 x 0.05
    gaps, t = [], 0.0
    for _ in range(3):
        due = up.next_timer()
        gaps.append(due - t)
        t = due
        up.handle_timer(t)
    assert gaps == pytest.approx([0.3, 0.6, 1.2])  # no loss expected: every timeout backs off
    up.handle_message(req(0), t + 0.01)  # progress: the back-off is over
    assert est.backoff == 0 and up.next_timer() == pytest.approx(t + 0.01 + est.rto_s)


# --- duplicates and resends


def test_a_duplicate_request_is_answered_once() -> None:
    up = MissionUpload(1, 1, mission(3), timeouts=paced(0.1))
    up.start(0.0)
    assert [o.seq for o in up.handle_message(req(0), 0.1)] == [0]
    # The same request again 20 ms later: the vehicle sent it before our item could
    # reach it (SRTT 0.1 s), so it is answered already.
    assert up.handle_message(req(0), 0.12) == [] and up.ignored_reasons["duplicate request"] == 1
    # Half a second later it is a real re-request: our item was lost.
    assert [o.seq for o in up.handle_message(req(0), 0.6)] == [0] and up.resends == 1


@pytest.mark.parametrize("server", SERVERS)
@pytest.mark.parametrize("seed", [1, 2, 3, 4])
def test_at_most_one_resend_in_flight(server: type, seed: int) -> None:
    """A resend is in flight for one round trip (0.4 s here: a satellite hop). PX4
    re-requests every 250 ms, faster than that, and ArduPilot answers every duplicate:
    still no second resend goes out before the first could have been answered."""
    latency = 0.2
    pair = Pair(server(1, 1), loss_up=0.3, loss_down=0.3, seed=seed, latency_s=latency)
    wire = Wire(pair)
    up = MissionUpload(1, 1, mission(10), timeouts=paced(2 * latency, 0.3))
    done = final(pair.run(up, limit_s=300))
    resends = wire.resend_times()
    assert isinstance(done, UploadCompleted) and len(resends) >= 3, (done, resends)
    gaps = [b - a for a, b in zip(resends, resends[1:])]
    assert min(gaps) >= 2 * latency - 1e-9, gaps


def test_invalid_sequence_after_a_resend_sends_the_awaited_item() -> None:
    up = MissionUpload(1, 1, mission(3), timeouts=paced(0.02))
    up.start(0.0)
    up.handle_message(req(0), 0.02)
    assert [o.seq for o in up.handle_timer(up.next_timer() or 0.0)] == [0]  # REQ 1 was lost
    out = up.handle_message(ack(m.MAV_MISSION_INVALID_SEQUENCE), 0.1)  # ArduPilot has item 0
    assert [o.seq for o in out] == [1] and up.pushes == 1
    # Not after an item sent on request: INVALID_SEQUENCE then says nothing new.
    up.handle_message(req(2), 0.15)
    assert up.handle_message(ack(m.MAV_MISSION_INVALID_SEQUENCE), 0.16) == [] and up.pushes == 1


def test_next_item_offered_every_other_timeout_only_to_a_silent_vehicle() -> None:
    up = MissionUpload(1, 1, mission(4), timeouts=paced(0.02))
    up.start(0.0)
    up.handle_message(req(0), 0.02)
    seqs = []
    for _ in range(4):
        seqs += [o.seq for o in up.handle_timer(up.next_timer() or 0.0)]
    assert seqs == [0, 1, 0, 1]  # PX4 ignores a duplicate silently: its request for 1 may be lost
    arducopter = MissionUpload(1, 1, mission(4), timeouts=paced(0.02))
    arducopter.start(0.0)
    arducopter.handle_message(req(0), 0.02)
    arducopter.handle_timer(arducopter.next_timer() or 0.0)  # resend 0 (pushable)
    arducopter.handle_message(ack(m.MAV_MISSION_INVALID_SEQUENCE), 0.08)  # -> item 1 pushed
    seqs = [o.seq for _ in range(3) for o in arducopter.handle_timer(arducopter.next_timer() or 0.0)]
    assert seqs == [1, 1, 1]  # it answers duplicates: INVALID_SEQUENCE leads, no offers


# --- never ACCEPTED assumed, both autopilots


@pytest.mark.parametrize("server", SERVERS)
@pytest.mark.parametrize("loss", [0.1, 0.3, 0.5, 0.7])
@pytest.mark.parametrize("seed", [1, 2, 3])
def test_accepted_only_when_the_vehicle_has_the_mission(server: type, loss: float, seed: int) -> None:
    old, new = mission(2, lat0=10.0), mission(10)
    vehicle = server(1, 1)
    vehicle.items = tuple(old)
    pair = Pair(vehicle, loss_up=loss, loss_down=loss, seed=seed, latency_s=0.005)
    done = final(pair.run(MissionUpload(1, 1, new, timeouts=paced(0.01, loss)), limit_s=200))
    if isinstance(done, UploadCompleted):
        assert vehicle.items == tuple(new)
    else:
        assert isinstance(done, UploadFailed) and vehicle.items in (tuple(old), tuple(new))
    if loss <= 0.5:
        assert isinstance(done, UploadCompleted), done


def test_px4_lost_final_ack_is_recovered_without_a_restart() -> None:
    vehicle = Px4MissionServer(1, 1)
    pair = Pair(vehicle)
    lost = [False]
    send = pair.down.send

    def drop_first_ack(msgs, now: float) -> None:
        keep = [x for x in msgs if lost[0] or x.get_type() != "MISSION_ACK"]
        lost[0] = lost[0] or len(keep) < len(list(msgs))
        send(keep, now)

    pair.down.send = drop_first_ack
    up = MissionUpload(1, 1, mission(4), timeouts=paced(0.02))
    done = final(pair.run(up))
    # The resent last item meets PX4 idle with that mission: ACCEPTED again (ArduPilot: ERROR, restart).
    assert lost[0] and isinstance(done, UploadCompleted) and up.restarts == 0
    assert pair.up.log.count("MISSION_COUNT") == 1 and vehicle.items == tuple(mission(4))


def test_upload_waits_out_a_px4_busy_with_a_download() -> None:
    vehicle = Px4MissionServer(1, 1)
    vehicle.items = tuple(mission(3, lat0=10.0))
    pair = Pair(vehicle)
    pair.down.drop_first = 0
    dl = MissionDownload(1, 1, timeouts=paced(0.02))
    pair.up.send(dl.start(pair.now), pair.now)
    pair.step(dl)  # REQUEST_LIST delivered, COUNT back: PX4 now sends the list (SENDLIST)
    pair.step(dl)
    up = MissionUpload(1, 1, mission(3), timeouts=paced(0.02))
    start = pair.now
    done = final(pair.run(up, limit_s=30))
    # Each COUNT met "busy" (MAV_MISSION_ERROR) until PX4 gave the download up after 5 s.
    assert isinstance(done, UploadCompleted) and up.restarts == 0
    assert pair.now - start == pytest.approx(PX4_TIMEOUT_S, abs=0.5)
    assert vehicle.items == tuple(mission(3))


# --- against the ideal, on a fake clock


@pytest.mark.parametrize("server", SERVERS)
@pytest.mark.parametrize("latency_s", [0.05, 0.2])
def test_median_within_twice_the_ideal_at_10_percent_with_delay(server: type, latency_s: float) -> None:
    loss, items = 0.1, 10
    times = []
    for seed in range(20):
        pair = Pair(server(1, 1), loss_up=loss, loss_down=loss, seed=seed, latency_s=latency_s)
        done = final(pair.run(MissionUpload(1, 1, mission(items), timeouts=paced(2 * latency_s, loss))))
        assert isinstance(done, UploadCompleted)
        times.append(done.elapsed_s)
    ideal = (items + 1) * 2 * latency_s / (1 - loss) ** 2
    assert statistics.median(times) <= 2 * ideal, (statistics.median(times), ideal)
