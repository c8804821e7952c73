"""The Cramér-Rao bound against a Monte-Carlo of the maximum-likelihood estimator."""
from __future__ import annotations

import numpy as np
import pytest

from models.estimator.baselines import maximum_likelihood
from models.lab.crb import median_error_of, snapshot_bound, track_bound
from models.estimator.likelihood import NoiseModel
from models.world.measurement import measure_p
from tests.models.helpers import scenes, true_p


@pytest.mark.parametrize("noise", [NoiseModel("lognormal", lognormal_sigma=0.02), NoiseModel("window", 5000)], ids=["lognormal", "window"])
def test_bound_matches_ml_covariance_at_high_snr(noise: NoiseModel) -> None:
    pos, jam, r_tau = scenes(1, 35.0, seed=11, r_tau_m=(25.0, 25.0))
    runs = 300
    pos_b, jam_b, r_b = np.repeat(pos, runs, 0), np.repeat(jam, runs, 0), np.repeat(r_tau, runs)
    pm = measure_p(true_p(pos_b, jam_b, r_b), np.random.default_rng(12), noise.kind, noise.window_packets, noise.lognormal_sigma)
    theta, _, _ = maximum_likelihood(pos_b, pm, noise)
    emp = np.cov((theta[:, :2] - jam_b).T)
    cov, r_std = snapshot_bound(jam, r_tau, pos, noise)
    ratio = np.trace(emp) / np.trace(cov[0])
    assert 0.75 < ratio < 1.35, ratio
    assert r_std[0] > 0


def test_bound_grows_with_distance_and_shrinks_along_a_track() -> None:
    noise = NoiseModel("window", 100)
    near = snapshot_bound(*scenes(1, 30.0, seed=1, r_tau_m=(20, 20))[1:], scenes(1, 30.0, seed=1)[0], noise)[0]
    far = snapshot_bound(*scenes(1, 90.0, seed=1, r_tau_m=(20, 20))[1:], scenes(1, 90.0, seed=1)[0], noise)[0]
    assert np.trace(far[0]) > 5 * np.trace(near[0])
    pos, _, _ = scenes(1, 0.0, seed=2)
    track = np.stack([pos[0] + [x, 0.0] for x in np.arange(0.0, 100.0, 2.5)])  # toward (120, 10)
    cov, _ = track_bound(np.array([120.0, 10.0]), 20.0, track, noise)
    tr = np.trace(cov, axis1=1, axis2=2)
    assert np.all(np.diff(tr) <= 1e-9 * tr[:-1]) and tr[-1] < tr[0] / 100
    win, _ = track_bound(np.array([120.0, 10.0]), 20.0, track, noise, times_s=np.arange(len(track)) * 0.5, window_s=5.0)
    assert np.trace(win[-1]) > tr[-1]


def test_median_error_of_a_round_gaussian() -> None:
    # |e| of a 2-D N(0, s^2 I) is Rayleigh: median s * sqrt(2 ln 2)
    e = median_error_of(np.repeat(np.eye(2)[None] * 4.0, 200, 0), np.random.default_rng(0))
    assert np.median(e) == pytest.approx(2.0 * np.sqrt(2 * np.log(2)), rel=0.05)
