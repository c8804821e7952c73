"""The estimator's input and output, as plain values shared by every estimator.

A ``Snapshot`` is what the swarm knows at one instant: each vehicle's position and
velocity in the local frame, its measured disruption P and dP/dt. An ``Estimate`` is a
list of jammers (most confident first), each with its uncertainty.
"""
from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np
from numpy.typing import NDArray


@dataclass
class Snapshot:
    """One instant of the swarm. Arrays: positions/velocities (N, 2) m and m/s; p, dpdt (N,)."""

    positions: NDArray[np.float64]
    velocities: NDArray[np.float64]
    p: NDArray[np.float64]
    dpdt: NDArray[np.float64]
    comm_range_m: float = 20.0
    p_tau: float = 0.5
    k: float = 1.0
    # How each P was measured, for weighting: packets per window (None: unknown/exact).
    window_packets: int | None = None
    t: float = 0.0
    # What each vehicle's radio measures (RADIO_STATUS, gcs.fleet.radio), NaN where unknown,
    # None when no vehicle reports it: received signal and noise (dBm, the vehicle side) and
    # the vehicle time of the reading (s); and whether each P was reported by the vehicle (JAM_P).
    rssi_dbm: NDArray[np.float64] | None = None
    noise_dbm: NDArray[np.float64] | None = None
    radio_t: NDArray[np.float64] | None = None
    p_reported: NDArray[np.bool_] | None = None
    # The vehicle time (s) each P was measured at (NaN: unknown, e.g. a link-loss P, which slides
    # with every frame), None when no vehicle says. Ticks and reports are not in step: a tick that
    # comes before a vehicle's next report (or after one lost on the link) carries the last P again,
    # and a P whose time an estimator has seen already is the same measurement, not a new one.
    p_t: NDArray[np.float64] | None = None

    @property
    def n(self) -> int:
        return int(self.positions.shape[0])

    def adjacency(self) -> NDArray[np.float64]:
        """Paper's A_ij: 1 where vehicles i != j are within comm range, else 0."""
        d = np.linalg.norm(self.positions[:, None, :] - self.positions[None, :, :], axis=-1)
        a = (d <= self.comm_range_m).astype(float)
        np.fill_diagonal(a, 0.0)
        return a


@dataclass
class JammerEstimate:
    """One estimated jammer: position (m), strength A in (0, 1), danger radius (m), uncertainty."""

    x: float
    y: float
    A: float
    r_tau_m: float
    cov_xy: NDArray[np.float64] = field(default_factory=lambda: np.eye(2) * 1e6)  # (2, 2) m^2
    r_tau_std_m: float = 1e3
    # the part of ``r_tau_std_m`` left when the link's failure point is taken as known (None: all of
    # it). The radio estimate's zone is where the link would fail, and that point is learned only from
    # loss near the cliff (models.estimator.interference): it does not shrink while the swarm stands off
    r_tau_std_placed_m: float | None = None
    # the nearest the link's failure contour lies to this jammer in any draw of its posterior (m; the
    # radio estimate's, None: unknown): how far in a radio's failure point may be (gcs.control.caution)
    fail_near_m: float | None = None

    @property
    def pos_std_m(self) -> float:
        """Root of the larger eigenvalue of the position covariance (m)."""
        return float(np.sqrt(np.max(np.linalg.eigvalsh(self.cov_xy))))

    @property
    def zone_std_m(self) -> float:
        """The danger zone's uncertainty (m): position and radius together, ``hypot(pos_std_m, r_tau_std_m)``."""
        return math.hypot(self.pos_std_m, self.r_tau_std_m)

    @property
    def placed_std_m(self) -> float:
        """How well the jammer itself is known (m): ``zone_std_m`` with the link's failure point taken as
        known (``r_tau_std_placed_m``); the same as ``zone_std_m`` for an estimate without one."""
        r = self.r_tau_std_m if self.r_tau_std_placed_m is None else self.r_tau_std_placed_m
        return math.hypot(self.pos_std_m, r)

    def to_dict(self) -> dict:
        return {
            "x": self.x,
            "y": self.y,
            "A": self.A,
            "r_tau_m": self.r_tau_m,
            "cov_xy": np.asarray(self.cov_xy).tolist(),
            "pos_std_m": self.pos_std_m,
            "r_tau_std_m": self.r_tau_std_m,
        }


@dataclass
class Estimate:
    """What an estimator believes: jammers most confident first; ``informative`` is False
    when the measurements carried no information (no vehicle measured any loss)."""

    jammers: list[JammerEstimate]
    informative: bool = True
    # Radio evidence beside the zones (models.estimator.interference): the smallest margin (dB)
    # of any vehicle's measured SINR over the SINR at which its link fails (inf: unknown), and what
    # the estimate rests on ("jam-p", "radio", "loss-only"; "" unknown).
    sinr_margin_db: float = float("inf")
    sensing: str = ""
    # where a vehicle's radio measured itself at the cliff, near the SINR its link fails at (M, 2) m:
    # inside the danger zone by measurement, whatever the fitted zone says (None: no radio evidence)
    cliff_xy: NDArray[np.float64] | None = None
    # each vehicle's own margin (dB) from its newest radio reading, where it is now, and that reading's age
    # (M, 4): x, y, margin, age s (None: no radio evidence); the caution gives each vehicle the speed its own
    # margin allows
    sinr_margins_xy: NDArray[np.float64] | None = None

    def to_dict(self) -> dict:
        return {"jammers": [j.to_dict() for j in self.jammers], "informative": self.informative}
