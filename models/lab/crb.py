"""The Cramér-Rao bound on locating a jammer, for a snapshot and along a track.

Fisher information of one measurement of P at a vehicle, for the parameters
theta = (x_j, y_j, s) of ``models.estimator.likelihood`` (s = ln(-ln A), that is minus the log of
the danger radius plus a constant):

- packet windows of n:  ``n / (P (1 - P)) (dP/dtheta)(dP/dtheta)^T`` (binomial);
- log-normal sigma:     ``(1 / sigma^2) (dlnP/dtheta)(dlnP/dtheta)^T``.

Independent measurements add. The bound is the inverse of the sum, at the truth; the
position block bounds the covariance of any unbiased position estimate, and the
danger radius's variance is ``r_tau^2 var(s)`` (delta method, as the estimators state
theirs). ``track_information`` sums the snapshots of a flight (optionally only those in
a sliding window), the bound the tracker is measured against.
"""
from __future__ import annotations

import numpy as np
from numpy.typing import NDArray

from models.estimator.gcn_posterior import CHI2_2_90  # the stated 90% region: d^2 <= this
from models.estimator.likelihood import NoiseModel, covariance, model_p, s_from_r_tau


def truth_theta(jammer_xy: NDArray, r_tau_m: NDArray, p_tau: float, k: float) -> NDArray:
    """True parameters (B, 3) from positions (B, 2) and danger radii (B,)."""
    return np.concatenate([np.asarray(jammer_xy, float), s_from_r_tau(r_tau_m, p_tau, k)[..., None]], axis=-1)


def information(theta: NDArray, pos: NDArray, noise: NoiseModel, k: float = 1.0, mask: NDArray | None = None) -> NDArray:
    """Fisher information (B, 3, 3) of snapshots ``pos`` (B, N, 2) about one jammer ``theta`` (B, 3)."""
    p, jac = model_p(theta[:, None, :], pos, k)
    if noise.kind == "window":
        fw = noise.window_packets / (p * (1.0 - p))
        wj = jac
    else:
        fw = noise.weights(np.ones_like(p))
        wj = jac / p[..., None]
    if mask is not None:
        fw = fw * mask
    return np.matmul(np.swapaxes(wj * fw[..., None], -1, -2), wj)


def bound(info: NDArray, r_tau_m: NDArray) -> tuple[NDArray, NDArray]:
    """(position covariance bound (B, 2, 2) m^2, danger-radius std bound (B,) m) from information."""
    cov = covariance(info)
    return cov[..., :2, :2], np.asarray(r_tau_m) * np.sqrt(np.maximum(cov[..., 2, 2], 0.0))


def snapshot_bound(
    jammer_xy: NDArray, r_tau_m: NDArray, pos: NDArray, noise: NoiseModel, p_tau: float = 0.5, k: float = 1.0
) -> tuple[NDArray, NDArray]:
    """CRB of B snapshots (pos (B, N, 2)) with one jammer each: (cov_xy (B,2,2), r_tau std (B,))."""
    theta = truth_theta(jammer_xy, r_tau_m, p_tau, k)
    return bound(information(theta, pos, noise, k), r_tau_m)


def track_information(
    jammer_xy: NDArray, r_tau_m: float, track_pos: NDArray, noise: NoiseModel, times_s: NDArray | None = None,
    window_s: float | None = None, p_tau: float = 0.5, k: float = 1.0,
) -> NDArray:
    """Cumulative Fisher information (T, 3, 3) along a track: at step t, the sum over the
    snapshots up to t (only those within ``window_s`` of t when given). ``track_pos`` (T, N, 2)."""
    t_len = track_pos.shape[0]
    theta = np.repeat(truth_theta(np.asarray(jammer_xy)[None], np.asarray([r_tau_m]), p_tau, k), t_len, axis=0)
    per = information(theta, track_pos, noise, k)  # (T, 3, 3)
    csum = np.cumsum(per, axis=0)
    if window_s is None or times_s is None:
        return csum
    start = np.searchsorted(np.asarray(times_s), np.asarray(times_s) - window_s, side="left")
    before = np.concatenate([np.zeros((1, 3, 3)), csum], axis=0)[start]
    return csum - before


def track_bound(
    jammer_xy: NDArray, r_tau_m: float, track_pos: NDArray, noise: NoiseModel, times_s: NDArray | None = None,
    window_s: float | None = None, p_tau: float = 0.5, k: float = 1.0,
) -> tuple[NDArray, NDArray]:
    """The track CRB at every step: (cov_xy (T, 2, 2), r_tau std (T,))."""
    info = track_information(jammer_xy, r_tau_m, track_pos, noise, times_s, window_s, p_tau, k)
    return bound(info, np.full(track_pos.shape[0], r_tau_m))


def median_error_of(cov_xy: NDArray, rng: np.random.Generator, draws: int = 64) -> NDArray:
    """Position errors (B * draws,) an efficient unbiased estimator with these covariances would make:
    draws of |e| with e ~ N(0, cov) per case (their median is the bound's median error)."""
    cov = np.asarray(cov_xy, float) + np.eye(2) * 1e-12
    chol = np.linalg.cholesky(cov)  # (B, 2, 2)
    z = rng.standard_normal((cov.shape[0], draws, 2))
    e = np.einsum("bij,bdj->bdi", chol, z)
    return np.linalg.norm(e, axis=-1).reshape(-1)


def inside_region(err_xy: NDArray, cov_xy: NDArray) -> NDArray:
    """True where the error (B, 2) lies inside the stated 90% region of covariance (B, 2, 2)."""
    cov = np.asarray(cov_xy, float) + np.eye(2) * 1e-12
    sol = np.linalg.solve(cov, np.asarray(err_xy, float)[..., None])[..., 0]
    d2 = np.sum(np.asarray(err_xy) * sol, axis=-1)
    return d2 <= CHI2_2_90
