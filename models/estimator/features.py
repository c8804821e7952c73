"""The swarm as a graph: adjacency and normalised per-vehicle features for the GCN.

Normalisation (why each step; docs/ESTIMATOR.md has the measurements):

- **Frame relative to the swarm.** Origin at the swarm's centroid, x axis along the
  swarm's mean velocity (heading), lengths divided by ``LENGTH_SCALE_M``. The network
  never sees world coordinates, so it works anywhere, and rotating the whole scene
  rotates its answer with it. A swarm slower than ``MIN_HEADING_SPEED_MPS`` has no
  heading; the frame then keeps the world's axes.
- **Velocities** in the same rotated frame, divided by ``SPEED_SCALE_MPS``.
- **ln P with a floor.** A window of n packets with no loss says only "P < ~1/n", so
  P is floored at ``0.5 / n`` (``1e-9`` for non-window measurements), logged and
  divided by ``LNP_SCALE``; a flag says "no loss measured", and the floor itself is a
  feature (how fine the measurement is).
- **dP/dt** twice: as d(ln P)/dt = (dP/dt) / max(P, floor) (what the geometry sets:
  ln(A) dr/dt), clipped, and scaled raw. dP/dt is *measured*:
  ``models.world.measurement.rate_from_history`` of two measurements ``RATE_DT_S`` apart.
- **Swarm-level (global) features**: ln N, the swarm's size, speed, measurement floor,
  comm range, and a ridge least-squares fit of ln P over the vehicles' frame positions
  (intercept and gradient): the direction ln P grows in points at the jammer.

The network's position output is in the frame; ``Frame.to_world`` maps it back.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from models.estimator.snapshot import Snapshot

FEATURE_VERSION = 1
LENGTH_SCALE_M = 50.0  # frame unit (m)
SPEED_SCALE_MPS = 5.0  # velocity unit (m/s)
LNP_SCALE = 10.0  # ln P divided by this
P_FLOOR_EXACT = 1e-9  # floor of P for non-window measurements
MIN_HEADING_SPEED_MPS = 0.2  # below this mean speed the frame keeps world axes
DLNP_CLIP = 3.0  # |d ln P / dt| clipped here (1/s)
DPDT_SCALE = 5.0  # raw dP/dt multiplied by this
GRADIENT_RIDGE = 0.01  # ridge of the ln P gradient fit (frame units squared)
NODE_FEATURES = ("x", "y", "vx", "vy", "lnp", "no_loss", "dlnp_dt", "dpdt", "ln_floor")
GLOBAL_FEATURES = ("ln_n", "radius", "speed", "ln_floor", "comm_range", "lnp_mean", "grad_x", "grad_y")


@dataclass
class Frame:
    """The swarm frame of each graph: world = origin + rotation @ (frame * scale_m)."""

    origin: NDArray[np.float64]  # (B, 2) m
    rotation: NDArray[np.float64]  # (B, 2, 2), columns: frame axes in world coordinates
    scale_m: float = LENGTH_SCALE_M

    def to_world(self, xy: NDArray, cov: NDArray | None = None) -> tuple[NDArray, NDArray | None]:
        """Frame points (B, 2) and covariances (B, 2, 2) to world metres / m^2."""
        world = self.origin + np.einsum("bij,bj->bi", self.rotation, xy * self.scale_m)
        if cov is None:
            return world, None
        c = (self.rotation @ cov @ np.swapaxes(self.rotation, -1, -2)) * self.scale_m**2  # a sixth of einsum's time
        return world, c

    def to_frame(self, world_xy: NDArray) -> NDArray:
        """World points (B, 2) m to frame units (B, 2)."""
        return np.einsum("bji,bj->bi", self.rotation, world_xy - self.origin) / self.scale_m


@dataclass
class GraphBatch:
    """B graphs padded to N nodes: what the GCN reads."""

    nodes: NDArray[np.float32]  # (B, N, F)
    adjacency: NDArray[np.float32]  # (B, N, N) 0/1, no self-loops, 0 on padding
    mask: NDArray[np.bool_]  # (B, N) True on real vehicles
    globals: NDArray[np.float32]  # (B, G)
    frame: Frame


def p_floor(window_packets: NDArray | int | None) -> NDArray[np.float64]:
    """Smallest P a measurement can tell from zero: 0.5/n for windows, else P_FLOOR_EXACT."""
    n = np.asarray(0 if window_packets is None else window_packets, dtype=float)
    return np.where(n > 0, 0.5 / np.maximum(n, 1.0), P_FLOOR_EXACT)


def adjacency(positions: NDArray, mask: NDArray, comm_range_m: float | NDArray) -> NDArray:
    """(B, N, N) paper's A_ij: 1 where two real vehicles i != j are within comm range."""
    # Squared distances coordinate by coordinate: no (B, N, N, 2) intermediate and no
    # square root, which is what makes 1,000 vehicles cheap (N^2 = 1e6 pairs).
    x, y = positions[..., 0], positions[..., 1]
    d2 = np.square(x[:, :, None] - x[:, None, :]) + np.square(y[:, :, None] - y[:, None, :])
    r = np.asarray(comm_range_m, dtype=float).reshape(-1, 1, 1)
    a = (d2 <= r * r) & mask[:, :, None] & mask[:, None, :]
    n = positions.shape[1]
    a &= ~np.eye(n, dtype=bool)[None]
    return a.astype(np.float32)


def swarm_frame(positions: NDArray, velocities: NDArray, mask: NDArray) -> Frame:
    """Centroid origin, x axis along the mean velocity (world axes when hovering)."""
    w = mask[..., None].astype(float)
    count = np.maximum(w.sum(axis=1), 1.0)  # (B, 1)
    origin = (positions * w).sum(axis=1) / count
    v = (velocities * w).sum(axis=1) / count
    speed = np.linalg.norm(v, axis=-1)
    theta = np.where(speed >= MIN_HEADING_SPEED_MPS, np.arctan2(v[:, 1], v[:, 0]), 0.0)
    c, s = np.cos(theta), np.sin(theta)
    rot = np.stack([np.stack([c, -s], -1), np.stack([s, c], -1)], -2)
    return Frame(origin=origin, rotation=rot)


def _gradient_fit(xy: NDArray, lnp: NDArray, mask: NDArray) -> NDArray:
    """Ridge fit ln P ~ a + g . xy over real vehicles: (B, 3) = (a, g_x, g_y)."""
    w = mask.astype(float)
    count = np.maximum(w.sum(axis=1), 1.0)
    mean_l = (lnp * w).sum(axis=1) / count
    xc = xy * w[..., None]  # frame origin is the centroid: xy already centred
    xtx = np.swapaxes(xc, 1, 2) @ xc + GRADIENT_RIDGE * np.eye(2)
    xty = (np.swapaxes(xc, 1, 2) @ ((lnp - mean_l[:, None]) * w)[..., None])[..., 0]
    # the 2x2 solve in closed form (numpy's batched LAPACK call costs ten times as much)
    a, b, d = xtx[:, 0, 0], xtx[:, 0, 1], xtx[:, 1, 1]
    det = a * d - b * b
    g = np.stack([d * xty[:, 0] - b * xty[:, 1], a * xty[:, 1] - b * xty[:, 0]], axis=1) / det[:, None]
    return np.concatenate([mean_l[:, None], g], axis=1)


def build_features(
    positions: NDArray,
    velocities: NDArray,
    p: NDArray,
    dpdt: NDArray,
    window_packets: NDArray | int | None = None,
    comm_range_m: float | NDArray = 20.0,
    mask: NDArray | None = None,
) -> GraphBatch:
    """Graphs for B snapshots of N vehicles: positions/velocities (B, N, 2), p/dpdt (B, N).

    ``window_packets`` (B,) or scalar: packets per window, 0/None for non-window P.
    ``mask`` (B, N) marks real vehicles when the batch is padded.
    """
    positions = np.asarray(positions, dtype=float)
    b, n, _ = positions.shape
    mask = np.ones((b, n), dtype=bool) if mask is None else np.asarray(mask, dtype=bool)
    frame = swarm_frame(positions, np.asarray(velocities, dtype=float), mask)
    # (p - origin) R: each row in the frame (matmul, not einsum: a quarter of the time)
    xy = ((positions - frame.origin[:, None, :]) @ frame.rotation) / LENGTH_SCALE_M
    vel = (np.asarray(velocities, dtype=float) @ frame.rotation) / SPEED_SCALE_MPS
    floor = np.broadcast_to(p_floor(window_packets), (b,))[:, None]  # (B, 1)
    p = np.asarray(p, dtype=float)
    lnp = np.log(np.maximum(p, floor)) / LNP_SCALE
    dlnp = np.clip(np.asarray(dpdt, dtype=float) / np.maximum(p, floor), -DLNP_CLIP, DLNP_CLIP)
    dps = np.clip(np.asarray(dpdt, dtype=float) * DPDT_SCALE, -DLNP_CLIP, DLNP_CLIP)
    ln_floor = np.broadcast_to(np.log(floor) / LNP_SCALE, (b, n))
    nodes = np.concatenate(
        [xy, vel, lnp[..., None], (p <= 0)[..., None], dlnp[..., None], dps[..., None], ln_floor[..., None]], axis=-1
    )
    nodes = nodes * mask[..., None]
    count = np.maximum(mask.sum(axis=1), 1)
    radius = np.sqrt((np.sum(xy**2, axis=-1) * mask).sum(axis=1) / count)
    speed = np.linalg.norm((vel * mask[..., None]).sum(axis=1) / count[:, None], axis=-1)
    comm = np.broadcast_to(np.asarray(comm_range_m, dtype=float), (b,)) / LENGTH_SCALE_M
    glob = np.concatenate(
        [np.stack([np.log(count) / np.log(100.0), radius, speed, ln_floor[:, 0], comm], -1),
         _gradient_fit(xy, lnp, mask)], axis=1,
    )
    return GraphBatch(
        nodes=nodes.astype(np.float32), adjacency=adjacency(positions, mask, comm_range_m),
        mask=mask, globals=glob.astype(np.float32), frame=frame,
    )


def from_snapshots(snapshots: list[Snapshot]) -> GraphBatch:
    """Graphs for a list of snapshots of any sizes (padded to the largest N)."""
    if not snapshots:
        raise ValueError("no snapshots")
    b, n = len(snapshots), max(s.n for s in snapshots)
    pos, vel = np.zeros((b, n, 2)), np.zeros((b, n, 2))
    p, dp = np.zeros((b, n)), np.zeros((b, n))
    mask = np.zeros((b, n), dtype=bool)
    for i, s in enumerate(snapshots):
        m = s.n
        pos[i, :m], vel[i, :m], p[i, :m], dp[i, :m], mask[i, :m] = s.positions, s.velocities, s.p, s.dpdt, True
    packets = np.array([s.window_packets or 0 for s in snapshots])
    comm = np.array([s.comm_range_m for s in snapshots], dtype=float)
    return build_features(pos, vel, p, dp, packets, comm, mask)
