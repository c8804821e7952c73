"""The flight tracker: converges along a flight, finds a second jammer, says when it knows nothing."""
from __future__ import annotations

from dataclasses import replace

import numpy as np
import pytest

from models.world.jamming import Jammer
from models.estimator.snapshot import Snapshot
from models.estimator.tracker import Tracker
from tests.models.helpers import flight


def _fly(tracker: Tracker, snaps: list[Snapshot]) -> list:
    return [tracker.update(s) for s in snaps]


@pytest.mark.parametrize("kind", ["window", "lognormal"])
def test_converges_along_a_flight(kind: str) -> None:
    jam = Jammer(150.0, 14.0, 0.966)  # r_tau 20 m, passed at 14 m abeam of the centroid track
    snaps = flight([jam], kind, seed=3, length_m=160.0)
    ests = _fly(Tracker(use_gcn=False), snaps)
    err = [np.hypot(e.jammers[0].x - jam.x, e.jammers[0].y - jam.y) for e in ests]
    d = [np.hypot(*(s.positions.mean(0) - [jam.x, jam.y])) for s in snaps]
    near = [e for e, dd in zip(err, d) if dd < 40]
    assert np.median(near) < 3.0
    assert np.median(err[:20]) > np.median(near)  # sharpens as the swarm approaches
    last = ests[-1].jammers[0]
    assert last.pos_std_m < 3.0 and abs(last.r_tau_m - 20.04) < 2.0 and last.r_tau_std_m < 2.0
    assert all(len(e.jammers) == 1 for e in ests[-40:])  # no phantom second jammer


def test_adds_a_second_jammer() -> None:
    jams = [Jammer(120.0, 12.0, 0.966), Jammer(220.0, -16.0, 0.97)]
    ests = _fly(Tracker(use_gcn=False), flight(jams, "window", seed=4, length_m=260.0))
    final = ests[-1]
    assert len(final.jammers) == 2
    found = sorted((j.x, j.y) for j in final.jammers)
    assert np.hypot(found[0][0] - 120, found[0][1] - 12) < 4 and np.hypot(found[1][0] - 220, found[1][1] + 16) < 4
    # ordered most confident first
    tr = [np.trace(j.cov_xy) for j in final.jammers]
    assert tr[0] <= tr[1]


def test_nothing_measured_is_not_informative() -> None:
    tr = Tracker(use_gcn=False)
    snap = flight([Jammer(150.0, 0.0, 0.966)], "window", packets=20)[0]
    snap.p = np.zeros(6)
    for i in range(5):
        snap.t = i * 0.5
        est = tr.update(snap)
        assert est.informative is False and est.jammers == []
    assert tr.distance_bound_ratio > 2.8


def test_vehicles_come_and_go_and_memory_is_bounded() -> None:
    tr = Tracker(use_gcn=False, window_s=10.0)
    snaps = flight([Jammer(100.0, 10.0, 0.966)], "window", seed=5, length_m=120.0)
    rng = np.random.default_rng(0)
    for s in snaps:
        keep = rng.random(6) < 0.7
        keep[0] = True
        est = tr.update(Snapshot(s.positions[keep], s.velocities[keep], s.p[keep], s.dpdt[keep], window_packets=100, t=s.t))
        assert tr.n_measurements <= 21 * 6
    assert est.informative and np.hypot(est.jammers[0].x - 100, est.jammers[0].y - 10) < 5


def test_early_in_a_flight_no_confident_phantom_and_the_region_holds() -> None:
    """Far from the jammer with windows of 20 packets (a lost packet here and there), the tracker
    is never confidently wrong, and its stated 90% region holds the truth most of the time."""
    from models.lab.crb import inside_region
    from models.lab.dataset import FlightConfig, sample_flights

    inside, phantom, far = [], 0, 0
    for f in sample_flights(4, 21, FlightConfig(noise_kind="window", window_packets=20)):
        tr = Tracker(use_gcn=False)
        for snap, d in zip(f.snapshots, f.distance_m):
            e = tr.update(snap)
            if d < 60 or not (e.informative and e.jammers):
                continue
            j = e.jammers[0]
            err = np.array([j.x, j.y]) - f.jammer[:2]
            far += 1
            inside.append(bool(inside_region(err[None], j.cov_xy[None])[0]))
            phantom += int(np.hypot(*err) > 50 and j.pos_std_m < 10)
    assert far > 100 and phantom == 0
    assert np.mean(inside) > 0.75, np.mean(inside)


def test_the_strength_prior_keeps_one_lost_packet_from_making_a_tiny_jammer() -> None:
    jam = Jammer(200.0, 10.0, 0.966)
    snaps = flight([jam], "window", packets=20, seed=8, length_m=40.0)
    for s in snaps:
        s.p = np.zeros(6)
    snaps[-1].p[2] = 0.05  # one packet of 20, at one vehicle
    tr = Tracker(use_gcn=False, min_events=1)
    ests = _fly(tr, snaps)
    j = ests[-1].jammers[0]
    assert j.r_tau_m > 3.0 and j.pos_std_m > 20.0  # a weak answer, not a 0.7 m jammer on the vehicle


def test_a_p_carried_again_is_not_counted_again() -> None:
    """The GCS's tick and a vehicle's JAM_P are not in step: a tick that comes before the next
    report carries the last P again, with the time it was measured at (``Snapshot.p_t``). Counted
    as a second measurement, it would shrink the stated uncertainty for nothing."""
    jam = Jammer(150.0, 14.0, 0.966)
    snaps = [s for s in flight([jam], "window", seed=3, length_m=160.0) if s.t <= 26.0]  # 20 m from it: Laplace regime

    def timed(s: Snapshot, t: float, p_t: float) -> Snapshot:
        return replace(s, t=t, p_t=np.full(s.n, p_t))

    once = [timed(s, s.t, s.t) for s in snaps]
    twice = [x for s in snaps for x in (timed(s, s.t, s.t), timed(s, s.t + 0.25, s.t))]
    unknown = [replace(x, p_t=None) for x in twice]
    std = {name: _fly(Tracker(use_gcn=False), seq)[-1].jammers[0].pos_std_m
           for name, seq in (("once", once), ("twice", twice), ("unknown", unknown))}
    assert std["twice"] == pytest.approx(std["once"], rel=0.01)
    assert std["unknown"] < 0.85 * std["once"]  # without the times each P counts twice: about 1 / sqrt(2)
