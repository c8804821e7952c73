"""Least squares over the tracker's window (``antijam eval``'s "LS on ln P, track window")."""
from __future__ import annotations

import numpy as np

from models.world.jamming import Jammer
from models.estimator.likelihood import NoiseModel, r_tau_from_s
from models.lab.track_baseline import TrackLeastSquares
from tests.models.helpers import flight


def test_converges_on_a_log_normal_flight_and_states_its_uncertainty() -> None:
    jam = Jammer(150.0, 14.0, 0.966)  # r_tau 20 m
    ls = TrackLeastSquares(NoiseModel("lognormal", 100, 0.1))
    out = [ls.update(s) for s in flight([jam], "lognormal", seed=3, length_m=160.0)]
    theta, cov = out[-1]
    assert np.hypot(theta[0] - jam.x, theta[1] - jam.y) < 3.0
    assert abs(float(r_tau_from_s(theta[2], 0.5, 1.0)) - 20.04) < 2.0
    assert np.all(np.linalg.eigvalsh(cov[:2, :2]) > 0) and np.sqrt(np.trace(cov[:2, :2])) < 5.0


def test_nothing_with_a_logarithm_gives_no_answer() -> None:
    ls = TrackLeastSquares(NoiseModel("window", 20))
    snap = flight([Jammer(150.0, 0.0, 0.966)], "window", packets=20)[0]
    snap.p = np.zeros(6)
    assert ls.update(snap) is None
