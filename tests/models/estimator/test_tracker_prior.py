"""The tracker takes the snapshot posterior as its first jammer's prior, fuses the flight's
measurements with it, and drops it once the flight's data contradict it."""
from __future__ import annotations

import numpy as np

from models.world.jamming import Jammer
from models.estimator.likelihood import s_from_r_tau
from models.estimator.snapshot_estimator import SnapshotEstimator
from models.estimator.tracker import SEED_PRIOR_WEIGHT, Tracker, sub_swarm
from tests.models.helpers import flight


def _first_informative(tr: Tracker, snaps: list) -> int:
    for i, s in enumerate(snaps):
        if tr.update(s).informative or tr._theta is not None:
            return i
    raise AssertionError("never informative")


def test_the_snapshot_posterior_is_the_first_jammers_prior() -> None:
    snaps = flight([Jammer(120.0, 12.0, 0.966)], "lognormal", seed=7, length_m=80.0)
    tr = Tracker()
    assert tr._snap_est is None or tr._snap_est.has_gcn
    i = _first_informative(tr, snaps)
    while tr._seed_prior is None:  # taken once the snapshot posterior is sure enough
        i += 1
        tr.update(snaps[i])
    theta, cov = SnapshotEstimator().posterior_one(sub_swarm(snaps[i]))
    mean, prec = tr._seed_prior
    np.testing.assert_allclose(mean, theta, rtol=1e-9, atol=1e-9)
    np.testing.assert_allclose(prec, SEED_PRIOR_WEIGHT * np.linalg.inv(cov), rtol=1e-6)
    prior = tr._prior(2)  # jammer 0: the posterior; jammer 1: the strength prior only
    np.testing.assert_allclose(prior.precision[0, :3, :3], prec)
    assert prior.precision[0, 3, 3] == 0.0 and prior.precision[0, 5, 5] > 0.0


def test_a_wrong_prior_is_dropped_and_the_track_still_converges() -> None:
    jam = Jammer(150.0, 14.0, 0.966)  # r_tau 20 m
    snaps = flight([jam], "window", seed=3, length_m=160.0)
    tr = Tracker()
    i = _first_informative(tr, snaps)
    wrong = np.array([40.0, -120.0, float(s_from_r_tau(8.0, 0.5, 1.0))])  # far off, a weak jammer, and sure
    tr._seed_prior, tr._seed_prior_taken = (wrong, np.diag([1.0 / 400.0, 1.0 / 400.0, 100.0])), True
    ests = [tr.update(s) for s in snaps[i + 1:]]
    assert tr._seed_prior is None  # the flight's data said it was wrong
    last = ests[-1].jammers[0]
    assert np.hypot(last.x - jam.x, last.y - jam.y) < 3.0 and abs(last.r_tau_m - 20.04) < 2.0


def test_without_the_gcn_there_is_no_snapshot_prior() -> None:
    snaps = flight([Jammer(120.0, 12.0, 0.966)], "lognormal", seed=7, length_m=60.0)
    tr = Tracker(use_gcn=False)
    _first_informative(tr, snaps)
    assert tr._seed_prior is None
