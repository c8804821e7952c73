"""Classical single-jammer estimators: weighted centroid, least squares on ln P, maximum likelihood.

All work on batches of snapshots as arrays: ``pos`` (B, N, 2) vehicle positions (m) and
``pm`` (B, N) measured P, with one noise model and one (P_tau, k) per batch; each
returns ``theta`` (B, 3) as (x, y, s) (see ``models.estimator.likelihood``) and a position/strength
covariance (B, 3, 3) from the Fisher information at the answer. ``to_estimate`` turns a
row into the shared ``Estimate``. A snapshot with no measured loss at all gets
``informative=False`` from ``to_estimate`` (there is nothing to locate).

- weighted centroid: the P-weighted mean of the positions, and the strength that best
  fits ln P from there (closed form).
- least squares on ln P: minimises ``sum (ln p - ln P)^2 / var(ln p)`` with the variance
  from the noise model at the *measured* p (``models.world.measurement.p_variance``), from many
  starts; windows with no loss have no logarithm and are dropped.
- maximum likelihood: the likelihood that matches the noise (binomial for packet windows,
  zero-loss windows included; log-normal otherwise) from many starts and optional seeds.
"""
from __future__ import annotations

import math

import numpy as np
from numpy.typing import NDArray

from models.estimator.likelihood import S_MAX, S_MIN, NoiseModel, covariance, fit, objective, s_from_r_tau
from models.world.measurement import p_variance
from models.estimator.snapshot import Estimate, JammerEstimate

# Multi-start grid: distances (m) from the swarm centroid, and directions.
START_DISTANCES_M = (10.0, 30.0, 60.0, 110.0, 200.0)
START_DIRECTIONS = 8
# Danger radius (m) assumed where the data cannot give the strength of a start.
DEFAULT_R_TAU_M = 20.0


def _closed_form_s(cx: NDArray, pos: NDArray, pm: NDArray, w: NDArray, k: float, p_tau: float) -> NDArray:
    """Best s for jammers at ``cx`` (B, S, 2) given ln P with weights w: ln P = ln k - beta r."""
    r = np.linalg.norm(pos[:, None, :, :] - cx[:, :, None, :], axis=-1)  # (B, S, N)
    y = np.log(k) - np.log(np.maximum(pm, 1e-300))[:, None, :]  # = beta r
    ww = w[:, None, :]
    beta = np.sum(ww * r * y, axis=-1) / np.maximum(np.sum(ww * r * r, axis=-1), 1e-300)
    fallback = s_from_r_tau(DEFAULT_R_TAU_M, p_tau, k)
    s = np.where(beta > 0, np.log(np.maximum(beta, 1e-300)), fallback)
    return np.clip(s, S_MIN, S_MAX)


def log_weights(pm: NDArray, noise: NoiseModel) -> NDArray:
    """1 / var(ln p) at the measured p, 0 where p = 0 (no logarithm)."""
    if noise.kind == "exact":
        return noise.weights(pm)
    n = noise.window_packets
    pc = np.minimum(pm, 1.0 - 0.5 / n) if noise.kind == "window" else pm
    var = p_variance(pc, noise.kind, n, noise.lognormal_sigma) / np.maximum(pc, 1e-12) ** 2
    return np.where(pm > 0, 1.0 / np.maximum(var, 1e-12), 0.0)


def weighted_centroid(pos: NDArray, pm: NDArray, noise: NoiseModel, p_tau: float = 0.5, k: float = 1.0) -> tuple[NDArray, NDArray]:
    """P-weighted centroid of the vehicles; strength by closed-form ln P fit. (theta, cov)."""
    wsum = np.sum(pm, axis=-1, keepdims=True)
    plain = np.mean(pos, axis=1)
    cx = np.where(wsum > 0, np.sum(pm[..., None] * pos, axis=1) / np.maximum(wsum, 1e-300), plain)
    s = _closed_form_s(cx[:, None, :], pos, pm, log_weights(pm, noise), k, p_tau)[:, 0]
    theta = np.concatenate([cx, s[:, None]], axis=-1)
    return theta, _cov_at(theta, pos, pm, noise, k)


def start_grid(pos: NDArray, pm: NDArray, w: NDArray, p_tau: float, k: float) -> NDArray:
    """Starting points (B, S, 3): a ring grid around the swarm, plus the weighted centroid."""
    center = np.mean(pos, axis=1)  # (B, 2)
    ang = np.arange(START_DIRECTIONS) * (2 * np.pi / START_DIRECTIONS)
    unit = np.stack([np.cos(ang), np.sin(ang)], axis=-1)  # (D, 2)
    ring = (np.asarray(START_DISTANCES_M)[:, None, None] * unit[None]).reshape(-1, 2)
    cx = center[:, None, :] + ring[None]
    wsum = np.sum(pm, axis=-1, keepdims=True)
    wc = np.where(wsum > 0, np.sum(pm[..., None] * pos, axis=1) / np.maximum(wsum, 1e-300), center)
    cx = np.concatenate([wc[:, None, :], cx], axis=1)
    s = _closed_form_s(cx, pos, pm, w, k, p_tau)
    return np.concatenate([cx, s[..., None]], axis=-1)


def multistart_fit(
    pos: NDArray, pm: NDArray, w: NDArray, kind: str, starts: NDArray, k: float, iters: int = 25
) -> tuple[NDArray, NDArray, NDArray]:
    """Fit from every start (B, S, 3); keep each problem's best. (theta (B,3), nll (B,), fisher)."""
    b, s, _ = starts.shape
    rep = lambda a: np.repeat(a, s, axis=0)  # noqa: E731 - local broadcast helper
    th, nll, fish = fit(starts.reshape(b * s, 1, 3), rep(pos), rep(pm), rep(w), kind, k, iters=iters)
    best = np.argmin(nll.reshape(b, s), axis=1)
    idx = np.arange(b) * s + best
    return th[idx, 0, :], nll[idx], fish[idx]


def least_squares(pos: NDArray, pm: NDArray, noise: NoiseModel, p_tau: float = 0.5, k: float = 1.0) -> tuple[NDArray, NDArray]:
    """Weighted least squares on ln P from the multi-start grid. (theta (B,3), cov (B,3,3))."""
    w = log_weights(pm, noise)
    theta, _, fisher = multistart_fit(pos, pm, w, "loggauss", start_grid(pos, pm, w, p_tau, k), k)
    return theta, covariance(fisher)


def maximum_likelihood(
    pos: NDArray,
    pm: NDArray,
    noise: NoiseModel,
    p_tau: float = 0.5,
    k: float = 1.0,
    seeds: NDArray | None = None,
    grid: bool = True,
    iters: int = 25,
) -> tuple[NDArray, NDArray, NDArray]:
    """ML fit for the noise model from ``seeds`` (B, S, 3) and/or the grid. (theta, cov, nll)."""
    w = noise.weights(pm)
    starts = [] if seeds is None else [np.asarray(seeds, dtype=float).reshape(pos.shape[0], -1, 3)]
    if grid or seeds is None:
        starts.append(start_grid(pos, pm, log_weights(pm, noise), p_tau, k))
    theta, nll, fisher = multistart_fit(pos, pm, w, noise.objective, np.concatenate(starts, axis=1), k, iters)
    return theta, covariance(fisher), nll


def _cov_at(theta: NDArray, pos: NDArray, pm: NDArray, noise: NoiseModel, k: float) -> NDArray:
    _, _, fisher = objective(theta[:, None, :], pos, pm, noise.weights(pm), noise.objective, k)
    return covariance(fisher)


def informative(pm: NDArray) -> NDArray:
    """True where at least one vehicle measured some loss."""
    return np.any(pm > 0, axis=-1)


def to_jammer(theta: NDArray, cov: NDArray, p_tau: float, k: float) -> JammerEstimate:
    """One (x, y, s) row and its 3x3 covariance as a ``JammerEstimate`` (r_tau std by the delta method)."""
    # on floats (``r_tau_from_s``, ``strength_from_s``): numpy's scalar calls were a tenth of a snapshot's time
    x, y, s = (float(v) for v in theta)
    beta = math.exp(s)
    r_tau = math.log(k / p_tau) / beta
    var_s = max(float(cov[2, 2]), 0.0)
    return JammerEstimate(
        x=x,
        y=y,
        A=math.exp(-beta),
        r_tau_m=r_tau,
        cov_xy=np.array(cov[:2, :2], dtype=float),
        r_tau_std_m=min(r_tau * math.sqrt(var_s), 1e9),
    )


def to_estimate(theta: NDArray, cov: NDArray, is_informative: bool, p_tau: float, k: float) -> Estimate:
    """A single-jammer ``Estimate``; a non-informative one lists no jammer (see module doc)."""
    if not is_informative:
        return Estimate(jammers=[], informative=False)
    return Estimate(jammers=[to_jammer(theta, cov, p_tau, k)], informative=True)
