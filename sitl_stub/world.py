"""The simulated world: point-mass vehicles near jammers, vectorised over the whole swarm.

Pure numpy, no MAVLink and no I/O. Positions are metres in the local frame (x east,
y north) around the scenario's home; altitudes are metres above home (the ground is
at 0). Every vehicle chases a goal ``(x, y, alt)`` with a speed limit and a bounded
acceleration, braking so that it stops on the goal. The autopilot layer sets goals;
the world reports which vehicles arrived, touched down or were jammed.

The jammed link: the true loss ``P`` of each vehicle (the probability that any one packet
is lost, ``models.world.field``: the paper's ``P = k A**r`` or the SINR world's) is
recomputed every step (its rate ``dP/dt`` along the velocity on request); where
``P > P_tau`` the vehicle is jammed for the rest of the run: it stops where it is (and
its link goes silent, see ``link.py``).
"""
from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
from numpy.typing import NDArray

from models.world.field import JammingField, PaperField
from models.world.jamming import Jammer

ACCEL_MPS2 = 2.5  # horizontal acceleration bound
CLIMB_MPS = 2.5  # ArduCopter PILOT_SPEED_UP default
DESCEND_MPS = 1.5  # ArduCopter PILOT_SPEED_DN / LAND_SPEED ballpark
FLY_ALT_M = 1.0  # below this a vehicle only moves vertically (takes off straight up)
ALT_TOL_M = 1.0  # a goal counts as reached within this altitude error


@dataclass(frozen=True)
class StepEvents:
    """What happened during one step: vehicle indices (0-based) of each kind."""

    arrived: NDArray[np.intp]
    landed: NDArray[np.intp]
    jammed: NDArray[np.intp]


@dataclass
class World:
    """N vehicles: state arrays of shape (N, 2) or (N,)."""

    pos: NDArray[np.float64]  # (N, 2) m
    jammers: list[Jammer] | JammingField  # a list: the paper's jammers
    p_tau: float
    speed_mps: float
    accel_mps2: float = ACCEL_MPS2
    vel: NDArray[np.float64] = field(init=False)  # (N, 2) m/s
    alt: NDArray[np.float64] = field(init=False)  # (N,) m above home
    vz: NDArray[np.float64] = field(init=False)  # (N,) m/s, up positive
    goal: NDArray[np.float64] = field(init=False)  # (N, 2) m
    goal_alt: NDArray[np.float64] = field(init=False)  # (N,) m
    speed: NDArray[np.float64] = field(init=False)  # (N,) m/s limit
    powered: NDArray[np.bool_] = field(init=False)  # motors running (armed)
    awaiting: NDArray[np.bool_] = field(init=False)  # report arrival at the goal
    radius: NDArray[np.float64] = field(init=False)  # (N,) m arrival radius
    law: JammingField = field(init=False)  # the world's loss law (models.world.field)
    p_true: NDArray[np.float64] = field(init=False)  # (N,) true loss P
    jammed: NDArray[np.bool_] = field(init=False)
    jammed_at: NDArray[np.float64] = field(init=False)  # s, NaN while not jammed
    flight_s: NDArray[np.float64] = field(init=False)  # (N,) s spent airborne with motors on

    def __post_init__(self) -> None:
        self.pos = np.array(self.pos, dtype=float).reshape(-1, 2)
        n = len(self.pos)
        self.vel = np.zeros((n, 2))
        self.alt = np.zeros(n)
        self.vz = np.zeros(n)
        self.goal = self.pos.copy()
        self.goal_alt = np.zeros(n)
        self.speed = np.full(n, float(self.speed_mps))
        self.powered = np.zeros(n, dtype=bool)
        self.awaiting = np.zeros(n, dtype=bool)
        self.radius = np.full(n, 2.0)
        self.jammed = np.zeros(n, dtype=bool)
        self.jammed_at = np.full(n, np.nan)
        self.flight_s = np.zeros(n)
        self.law = PaperField(list(self.jammers), self.p_tau) if isinstance(self.jammers, list) else self.jammers
        self.p_true = self.law.loss(self.pos)

    @property
    def n(self) -> int:
        """Number of vehicles."""
        return len(self.pos)

    def p_rate(self) -> NDArray[np.float64]:
        """dP/dt (1/s) of every vehicle now, along its velocity (asked for, not kept each step)."""
        return self.law.rate(self.pos, self.vel)

    def airborne(self) -> NDArray[np.bool_]:
        """Vehicles off the ground."""
        return self.alt > 0.05

    # --- goals, set by the autopilot -------------------------------------------------
    def set_goal(self, i: int, x: float, y: float, alt_m: float, radius_m: float | None = None) -> None:
        """Fly vehicle ``i`` to ``(x, y)`` at ``alt_m``; report arrival within ``radius_m`` if given."""
        self.goal[i] = (x, y)
        self.goal_alt[i] = max(0.0, alt_m)
        self.awaiting[i] = radius_m is not None
        if radius_m is not None:
            self.radius[i] = max(0.1, radius_m)

    def hold(self, i: int, alt_m: float | None = None) -> None:
        """Stop vehicle ``i`` where braking brings it (and stay there), at ``alt_m`` or its altitude."""
        v = self.vel[i]
        stop = self.pos[i] + v * float(np.linalg.norm(v)) / (2.0 * self.accel_mps2)
        self.set_goal(i, float(stop[0]), float(stop[1]), float(self.alt[i] if alt_m is None else alt_m))

    # --- time ------------------------------------------------------------------------
    def step(self, dt: float, now: float) -> StepEvents:
        """Advance every vehicle by ``dt`` seconds; ``now`` is the time at the end of the step."""
        was_up = self.airborne()
        free = self.powered & ~self.jammed
        self._vertical(dt, free)
        self._horizontal(dt, free & (self.alt >= FLY_ALT_M))
        self.vel[~free] = 0.0
        self.p_true = self.law.loss(self.pos)
        newly = np.flatnonzero((self.p_true > self.p_tau) & ~self.jammed)
        self.jammed[newly] = True
        self.jammed_at[newly] = now
        self.vel[newly] = 0.0
        self.vz[newly] = 0.0
        landed = np.flatnonzero(was_up & ~self.airborne() & free)
        self.flight_s += dt * (self.powered & self.airborne())
        return StepEvents(self._arrivals(free), landed, newly)

    def _vertical(self, dt: float, free: NDArray[np.bool_]) -> None:
        dz = self.goal_alt - self.alt
        vz = np.clip(dz / dt, -DESCEND_MPS, CLIMB_MPS)
        self.vz = np.where(free, vz, 0.0)
        self.alt = np.maximum(self.alt + self.vz * dt, 0.0)

    def _horizontal(self, dt: float, moving: NDArray[np.bool_]) -> None:
        to = self.goal - self.pos
        d = np.linalg.norm(to, axis=1)
        # fastest speed from which the vehicle can still stop on the goal
        v_max = np.minimum(self.speed, np.sqrt(2.0 * self.accel_mps2 * d))
        v_max = np.minimum(v_max, d / dt)
        with np.errstate(invalid="ignore", divide="ignore"):
            v_des = np.where(d[:, None] > 1e-6, to / d[:, None] * v_max[:, None], 0.0)
        dv = v_des - self.vel
        dv_n = np.linalg.norm(dv, axis=1)
        scale = np.minimum(1.0, self.accel_mps2 * dt / np.maximum(dv_n, 1e-12))
        vel = self.vel + dv * scale[:, None]
        self.vel = np.where(moving[:, None], vel, 0.0)
        self.pos = self.pos + self.vel * dt

    def _arrivals(self, free: NDArray[np.bool_]) -> NDArray[np.intp]:
        d = np.linalg.norm(self.goal - self.pos, axis=1)
        near = (d <= self.radius) & (np.abs(self.alt - self.goal_alt) <= ALT_TOL_M)
        hit = np.flatnonzero(self.awaiting & free & near)
        self.awaiting[hit] = False
        return hit
