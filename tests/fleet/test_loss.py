"""Link loss by window (``gcs.fleet.loss``) as a vehicle and the swarm's snapshot see it: the
P the estimator gets is the share over the newest window, and the snapshot's ``window_packets`` is the
number of frames that share was counted over."""
from __future__ import annotations

from gcs.fleet.loss import BUCKET_S, RECENT_S, LossWindows
from gcs.fleet.swarm import Swarm
from models.world.geo import Home
from tests.fleet.helpers import Radio, heartbeat, position

HOME = Home(36.0, 127.0, 30.0)


def _fly(swarm: Swarm, radio: Radio, sysid: int, t0: float, seconds: float, lose_every: int = 0) -> None:
    """Heartbeat and position frames at 10 Hz; every ``lose_every``-th frame lost."""
    for i in range(int(seconds * 10)):
        if lose_every and i % lose_every == 0:
            radio.skip()
            continue
        swarm.handle(radio.frame(position(t0 + i / 10, 36.0, 127.0)), "link", 0.0)


def test_windows_count_sent_and_lost_frames_per_bucket_of_vehicle_time() -> None:
    w = LossWindows()
    w.observe(0.0, 1, 1)
    w.observe(BUCKET_S, 11, 9)  # 10 frames sent, 8 of them received
    w.observe(2 * BUCKET_S, 21, 19)
    assert list(w.buckets) == [(2, 10), (0, 10)]
    assert w.pooled(BUCKET_S) == (0, 10) and w.pooled(BUCKET_S, skip_s=BUCKET_S) == (2, 10)
    w.observe(0.1, 22, 20)  # vehicle time went back: a restart
    assert not w.buckets


def test_the_estimators_p_is_the_newest_windows_share_over_the_frames_it_counts() -> None:
    swarm, r = Swarm(HOME), Radio(3)
    swarm.handle(r.frame(heartbeat()), "link", 0.0)
    _fly(swarm, r, 3, 0.0, 6.0)  # no loss
    _fly(swarm, r, 3, 6.0, RECENT_S + 0.2, lose_every=4)  # a quarter lost
    v = swarm.vehicles[3]
    assert v.p_source == "link-loss"
    assert 0.2 <= v.p <= 0.3
    assert v.loss_packets is not None and 15 <= v.loss_packets <= 25  # about 2 s of 10 Hz frames, not 200
    lost, sent = v.sources["link"].windows.recent()
    assert sent == v.loss_packets and round(v.p * v.loss_packets) == lost  # the share is lost / counted
    assert swarm.snapshot().window_packets == v.loss_packets
    t = v.loss_trend
    assert t.before[0] == 0 and t.before[1] > 0  # the window before saw none lost


def test_the_snapshot_weights_every_p_by_the_fewest_frames_any_was_counted_over() -> None:
    swarm, a, b = Swarm(HOME), Radio(1), Radio(2)
    for s, r in ((1, a), (2, b)):
        swarm.handle(r.frame(heartbeat()), "link", 0.0)
    _fly(swarm, a, 1, 0.0, 4.0)
    _fly(swarm, b, 2, 0.0, 4.0, lose_every=2)  # half lost: fewer frames counted
    n1, n2 = swarm.vehicles[1].loss_packets, swarm.vehicles[2].loss_packets
    assert n1 and n2 and swarm.snapshot().window_packets == min(n1, n2)
