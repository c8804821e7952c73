"""Classical estimators and the snapshot estimator, against the jamming model."""
from __future__ import annotations

import numpy as np
import pytest

from models.estimator.baselines import informative, least_squares, maximum_likelihood, to_estimate, weighted_centroid
from models.lab.crb import inside_region
from models.estimator.likelihood import NoiseModel, r_tau_from_s
from models.world.measurement import measure_p
from models.estimator.snapshot import Snapshot
from models.estimator.snapshot_estimator import SnapshotEstimator, distance_bound_ratio
from tests.models.helpers import scenes, true_p


def _errors(theta: np.ndarray, jam: np.ndarray, r_tau: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    return np.linalg.norm(theta[:, :2] - jam, axis=1), np.abs(r_tau_from_s(theta[:, 2], 0.5, 1.0) - r_tau)


@pytest.mark.parametrize("distance_m", [25.0, 60.0, 120.0])
def test_exact_p_gives_the_jammer_exactly(distance_m: float) -> None:
    pos, jam, r_tau = scenes(40, distance_m, seed=1)
    pm = true_p(pos, jam, r_tau)
    exact = NoiseModel("exact")
    for theta in (least_squares(pos, pm, exact)[0], maximum_likelihood(pos, pm, exact)[0]):
        e_pos, e_r = _errors(theta, jam, r_tau)
        assert e_pos.max() < 1e-3 and e_r.max() < 1e-3


def test_weighted_centroid_leans_toward_the_jammer() -> None:
    pos, jam, r_tau = scenes(40, 40.0, seed=2)
    theta, _ = weighted_centroid(pos, true_p(pos, jam, r_tau), NoiseModel("exact"))
    # closer to the jammer than the plain centroid (the origin), but nowhere near exact
    assert np.all(np.linalg.norm(theta[:, :2] - jam, axis=1) < 40.0)


@pytest.mark.parametrize("noise", [NoiseModel("lognormal", lognormal_sigma=0.1), NoiseModel("window", 100)], ids=["lognormal", "window100"])
def test_noisy_near_jammer_within_a_few_metres(noise: NoiseModel) -> None:
    pos, jam, r_tau = scenes(200, 30.0, seed=3)
    pm = measure_p(true_p(pos, jam, r_tau), np.random.default_rng(4), noise.kind, noise.window_packets, noise.lognormal_sigma)
    ls, _ = least_squares(pos, pm, noise)
    snaps = [Snapshot(pos[i], np.zeros((6, 2)), pm[i], np.zeros(6), window_packets=noise.window_packets if noise.kind == "window" else None)
             for i in range(len(pos))]
    ests = SnapshotEstimator(use_gcn=False).estimate_batch(snaps)
    mine = np.array([[e.jammers[0].x, e.jammers[0].y] for e in ests])
    e_ls = _errors(ls, jam, r_tau)[0]
    e_me = np.linalg.norm(mine - jam, axis=1)
    assert np.median(e_ls) < 9.0 and np.median(e_me) < 9.0
    assert np.median(e_me) <= 1.1 * np.median(e_ls)
    # the stated 90% region holds the truth about 90% of the time
    cov = np.stack([e.jammers[0].cov_xy for e in ests])
    share = np.mean(inside_region(mine - jam, cov))
    assert 0.8 <= share <= 0.97, share


def test_no_loss_is_not_informative_and_bounds_the_distance() -> None:
    pos, _, _ = scenes(1, 300.0, seed=5)
    snap = Snapshot(pos[0], np.zeros((6, 2)), np.zeros(6), np.zeros(6), window_packets=20)
    est = SnapshotEstimator(use_gcn=False).estimate(snap)
    assert not est.informative and est.jammers == []
    assert not informative(np.zeros((1, 6)))[0]
    # 0 of 20 packets lost: P < 0.139 at 95%, so r > log(0.139)/log(0.5) = 2.85 r_tau
    assert distance_bound_ratio(NoiseModel("window", 20)) == pytest.approx(2.85, abs=0.01)
    assert to_estimate(np.zeros(3), np.eye(3), False, 0.5, 1.0).informative is False
