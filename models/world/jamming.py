"""The jamming model of the paper (Section II), vectorised with numpy.

One jammer at distance r disrupts a link with probability ``P = k * A**r``
(0 < A < 1, 0 < P < 1). The link is lost where ``P > P_tau``, that is inside the
danger radius ``r_tau = log_A(P_tau / k)``. Several jammers combine as independent
events: ``P = 1 - prod_j (1 - P_j)``.

Positions are metres in the local frame (x east, y north). Every function accepts
arrays of positions of shape (..., 2) and jammer arrays of shape (J,) / (J, 2).
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike, NDArray

# P is kept strictly inside (0, 1): the model's own bounds, and log P stays finite.
P_EPS = 1e-12


@dataclass(frozen=True)
class Jammer:
    """One jammer: position (m, local frame), strength A in (0, 1), and k."""

    x: float
    y: float
    A: float
    k: float = 1.0

    def r_tau(self, p_tau: float) -> float:
        """Danger radius in metres for the loss threshold ``p_tau``."""
        return danger_radius(self.A, p_tau, self.k)


def danger_radius(A: ArrayLike, p_tau: float, k: float = 1.0) -> NDArray[np.float64] | float:
    """``r_tau = log_A(P_tau / k)`` in metres (paper eq. 2); 0 where P_tau >= k."""
    A = np.asarray(A, dtype=float)
    _check_strength(A)
    r = np.log(p_tau / k) / np.log(A)
    r = np.maximum(r, 0.0)
    return float(r) if r.ndim == 0 else r


def strength_for_radius(r_tau_m: ArrayLike, p_tau: float, k: float = 1.0) -> NDArray[np.float64] | float:
    """The A that gives danger radius ``r_tau_m``: ``A = (P_tau / k) ** (1 / r_tau)``."""
    r = np.asarray(r_tau_m, dtype=float)
    if np.any(r <= 0):
        raise ValueError("r_tau_m must be > 0")
    if not 0 < p_tau < k:
        raise ValueError("need 0 < p_tau < k")
    A = (p_tau / k) ** (1.0 / r)
    return float(A) if A.ndim == 0 else A


def _check_strength(A: NDArray[np.float64]) -> None:
    if np.any((A <= 0) | (A >= 1)):
        raise ValueError("jammer strength A must be in (0, 1)")


def _as_arrays(jammers: list[Jammer]) -> tuple[NDArray, NDArray, NDArray]:
    pos = np.array([[j.x, j.y] for j in jammers], dtype=float).reshape(-1, 2)
    A = np.array([j.A for j in jammers], dtype=float)
    k = np.array([j.k for j in jammers], dtype=float)
    _check_strength(A)
    return pos, A, k


def single_disruption(positions: ArrayLike, jammers: list[Jammer]) -> NDArray[np.float64]:
    """Per-jammer disruption ``P_j = k_j A_j**r_j``: shape (..., J)."""
    pos, A, k = _as_arrays(jammers)
    p = np.asarray(positions, dtype=float)[..., None, :]  # (..., 1, 2)
    r = np.linalg.norm(p - pos, axis=-1)  # (..., J)
    return np.clip(k * A**r, P_EPS, 1.0 - P_EPS)


def disruption(positions: ArrayLike, jammers: list[Jammer]) -> NDArray[np.float64]:
    """Combined disruption probability P at each position: shape (...)."""
    if not jammers:
        return np.zeros(np.asarray(positions).shape[:-1])
    pj = single_disruption(positions, jammers)
    return np.clip(1.0 - np.prod(1.0 - pj, axis=-1), 0.0, 1.0 - P_EPS)


def disruption_rate(positions: ArrayLike, velocities: ArrayLike, jammers: list[Jammer]) -> NDArray[np.float64]:
    """dP/dt (1/s) for vehicles at ``positions`` moving with ``velocities`` (m/s).

    For one jammer ``dP/dt = P ln(A) dr/dt`` with ``dr/dt = (p - j) . v / r``; with several,
    ``dP/dt = sum_j dP_j/dt * prod_{l != j} (1 - P_l)``.
    """
    if not jammers:
        return np.zeros(np.asarray(positions).shape[:-1])
    pos, A, _ = _as_arrays(jammers)
    p = np.asarray(positions, dtype=float)[..., None, :]
    v = np.asarray(velocities, dtype=float)[..., None, :]
    d = p - pos  # (..., J, 2)
    r = np.maximum(np.linalg.norm(d, axis=-1), 1e-9)
    dr_dt = np.sum(d * v, axis=-1) / r
    pj = single_disruption(positions, jammers)
    dpj = pj * np.log(A) * dr_dt  # (..., J)
    survive = 1.0 - pj
    total = np.prod(survive, axis=-1, keepdims=True)
    others = total / np.maximum(survive, P_EPS)
    return np.sum(dpj * others, axis=-1)


def is_jammed(positions: ArrayLike, jammers: list[Jammer], p_tau: float) -> NDArray[np.bool_]:
    """True where the combined disruption exceeds the loss threshold (the link is dead)."""
    return disruption(positions, jammers) > p_tau


def clearance(positions: ArrayLike, jammers: list[Jammer], p_tau: float) -> NDArray[np.float64]:
    """Distance (m) from each position to the nearest single-jammer danger-disc edge.

    Negative inside a disc. (With several overlapping jammers the combined danger
    region is a little larger than the union of discs; ``is_jammed`` is the truth.)
    """
    pos, A, k = _as_arrays(jammers)
    p = np.asarray(positions, dtype=float)[..., None, :]
    r = np.linalg.norm(p - pos, axis=-1)
    r_tau = np.maximum(np.log(p_tau / k) / np.log(A), 0.0)
    return np.min(r - r_tau, axis=-1)
