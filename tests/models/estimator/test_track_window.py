"""The tracker's bounded window: thinning keeps the newest ticks whole and the fit honest."""
from __future__ import annotations

import numpy as np

from models.world.jamming import Jammer, disruption
from models.world.measurement import measure_p
from models.estimator.snapshot import Snapshot
from models.estimator.track_window import MeasurementWindow
from models.estimator.tracker import Tracker, sub_swarm
from models.world import formation


def _push(win: MeasurementWindow, ticks: int, n: int) -> None:
    for k in range(ticks):
        pos = np.column_stack([np.arange(n, dtype=float), np.full(n, float(k))])
        win.push(0.5 * k, pos, np.full(n, k / 100.0), np.ones(n))


def test_small_window_is_kept_whole_and_old_ticks_leave() -> None:
    win = MeasurementWindow(window_s=5.0, max_measurements=1000)
    _push(win, 40, 6)
    pos, pm, w = win.arrays()
    assert len(win) == 11 and pm.shape == (1, 66) and pos.shape == (1, 66, 2) and w.shape == (1, 66)
    assert np.isclose(pm.min(), 0.29)  # t = 14.5 s is the oldest within 5 s of 19.5 s


def test_large_window_is_thinned_to_the_cap_newest_whole() -> None:
    win = MeasurementWindow(window_s=30.0, max_measurements=4000)
    _push(win, 60, 1000)
    assert win.raw_size == 60_000
    pos, pm, _ = win.arrays()
    assert 3000 <= pm.shape[1] <= 4000
    newest = pos[0][np.isclose(pos[0][:, 1], 59.0)]
    assert len(newest) == 1000  # the newest tick is whole
    oldest = pos[0][np.isclose(pos[0][:, 1], 0.0)]
    assert 0 < len(oldest) < 100  # old ticks thinned, not dropped


def test_thousand_vehicles_fit_on_a_thinned_window_and_stay_calibrated() -> None:
    jam = Jammer(60.0, 5.0, 0.966)
    grid = formation.slots(1000, "grid", 10.0, 0.0)
    grid -= grid.mean(axis=0) + [200.0, 0.0]
    rng = np.random.default_rng(1)
    tr = Tracker(use_gcn=False)
    for k in range(24):
        pos = grid + [2.5 * k, 0.0]
        pm = measure_p(disruption(pos, [jam]), rng, "window", 100)
        est = tr.update(Snapshot(pos, np.tile([5.0, 0.0], (1000, 1)), pm, np.zeros(1000), window_packets=100, t=0.5 * k))
    assert tr.n_measurements <= 4000
    j = est.jammers[0]
    err = np.array([j.x - jam.x, j.y - jam.y])
    d2 = err @ np.linalg.solve(j.cov_xy, err)
    assert np.hypot(*err) < 3.0 and d2 < 13.8, (err, d2)  # inside the 99.9% region
    assert len(est.jammers) == 1


def test_sub_swarm_is_compact_around_the_most_jammed_vehicle() -> None:
    pos = formation.slots(100, "grid", 10.0, 0.0)
    p = np.zeros(100)
    p[37] = 0.2
    snap = Snapshot(pos, np.zeros_like(pos), p, np.zeros(100))
    sub = sub_swarm(snap, 16)
    assert sub.n == 16 and 0.2 in sub.p
    assert np.max(np.linalg.norm(sub.positions - pos[37], axis=1)) < 30.0
    assert sub_swarm(Snapshot(pos[:6], np.zeros((6, 2)), p[:6], np.zeros(6)), 16).n == 6
