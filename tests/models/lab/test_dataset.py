"""The simulated data set: reproducible, measured like the stub's radios, flown like a swarm."""
from __future__ import annotations

import numpy as np
import pytest

from models.lab.dataset import FlightConfig, sample_flights, sample_snapshots, with_vehicles
from models.world.jamming import Jammer, danger_radius, disruption
from models.world.measurement import rate_from_history


def test_same_seed_same_data_other_seed_other_data() -> None:
    a, b, c = sample_snapshots(500, seed=3), sample_snapshots(500, seed=3), sample_snapshots(500, seed=4)
    for name in ("positions", "velocities", "p", "dpdt", "jammer", "r_tau", "window_packets"):
        np.testing.assert_array_equal(getattr(a, name), getattr(b, name))
    assert not np.allclose(a.jammer, c.jammer)


def test_shapes_and_snapshot_view() -> None:
    s = sample_snapshots(64, seed=0)
    assert len(s) == 64
    assert s.positions.shape == (64, 6, 2) and s.velocities.shape == (64, 6, 2)
    assert s.p.shape == s.p_true.shape == s.dpdt.shape == (64, 6)
    assert s.jammer.shape == (64, 3) and s.r_tau.shape == (64,)
    snap = s.snapshot(5)
    assert snap.n == 6 and snap.comm_range_m == 20.0 and snap.p_tau == 0.5
    np.testing.assert_array_equal(snap.p, s.p[5])
    assert snap.window_packets == (s.window_packets[5] or None)


def test_truth_follows_the_jamming_model() -> None:
    s = sample_snapshots(50, seed=1)
    for i in range(50):
        jam = Jammer(s.jammer[i, 0], s.jammer[i, 1], s.jammer[i, 2])
        np.testing.assert_allclose(s.p_true[i], disruption(s.positions[i], [jam]), rtol=1e-9, atol=1e-12)
        assert danger_radius(s.jammer[i, 2], 0.5) == pytest.approx(s.r_tau[i])
    assert 8.0 <= s.r_tau.min() and s.r_tau.max() <= 40.0


def test_measurements_are_noisy_windows_and_rates_come_from_two_measurements() -> None:
    s = sample_snapshots(3000, seed=2)
    assert set(np.unique(s.noise_kind)) == {"window", "lognormal"}
    assert set(np.unique(s.window_packets)) == {0, 20, 100}
    for n in (20, 100):
        m = s.window_packets == n
        # a window of n packets can only report k/n, and the rate (1 s apart) steps of 1/n per s
        np.testing.assert_allclose(s.p[m] * n, np.round(s.p[m] * n), atol=1e-9)
        np.testing.assert_allclose(s.dpdt[m] * n, np.round(s.dpdt[m] * n), atol=1e-9)
    assert not np.allclose(s.p, s.p_true)


def test_swarm_mostly_outside_the_danger_disc_and_distances_span_the_bands() -> None:
    s = sample_snapshots(5000, seed=5)
    nearest = np.linalg.norm(s.positions - s.jammer[:, None, :2], axis=-1).min(axis=1)
    inside = nearest < s.r_tau
    assert 0.0 < inside.mean() < 0.06
    d = s.distance_m
    for lo, hi in ((0, 30), (30, 60), (60, 100), (100, 1e9)):
        assert ((d >= lo) & (d < hi)).mean() > 0.05


def test_other_sizes_and_fixed_noise() -> None:
    cfg = with_vehicles(FlightConfig(noise_kind="window", window_packets=20), 11, "grid")
    s = sample_snapshots(40, seed=0, cfg=cfg)
    assert s.positions.shape == (40, 11, 2)
    assert set(s.window_packets.tolist()) == {20}


def test_flights_in_time_order_pass_the_jammer_outside_its_disc() -> None:
    flights = sample_flights(5, seed=9, dt_s=0.5)
    again = sample_flights(5, seed=9, dt_s=0.5)
    for f, g in zip(flights, again):
        np.testing.assert_array_equal(f.distance_m, g.distance_m)
        t = np.array([s.t for s in f.snapshots])
        np.testing.assert_allclose(np.diff(t), 0.5)
        assert len(f.distance_m) == len(f.snapshots)
        i = int(np.argmin(f.distance_m))
        assert 0 < i < len(t) - 1  # approaches, then leaves
        assert f.distance_m[0] > 100.0
        for snap in f.snapshots:
            assert np.linalg.norm(snap.positions - f.jammer[:2], axis=-1).min() > f.r_tau


def test_rate_from_history_is_a_difference_quotient() -> None:
    np.testing.assert_allclose(rate_from_history([0.3, 0.1], [0.1, 0.2], 0.5), [0.4, -0.2])
    with pytest.raises(ValueError):
        rate_from_history([0.1], [0.1], 0.0)
