"""The shipped GCN for one small graph in numpy float64: the fast path of a single snapshot.

Why: for one six-vehicle graph torch spends ~5-20 us of dispatch per operation, several
times the arithmetic; the same two-layer network as a handful of numpy matrix products
on arrays of a few kB costs a fraction of that. The weights are read once from the torch
module (``NumpyGcn.from_torch``); the answer equals ``JammerGcn.forward`` to float32
rounding (tested on random graphs and on the stored fixture).

``graph_one`` is ``models.estimator.features.build_features`` for one snapshot (B = 1, no padding),
written for small arrays: the same frame, node and swarm-level features (tested equal).
"""
from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from models.estimator import features as feat
from models.estimator.gcn import GcnConfig, JammerGcn

_LN100 = math.log(100.0)


@dataclass
class OneGraph:
    """One swarm graph as the network reads it, and its frame (world = origin + rot @ (frame * L))."""

    nodes: NDArray[np.float64]  # (N, F)
    a_hat: NDArray[np.float64]  # (N, N) D^-1/2 (A + I) D^-1/2
    globals: NDArray[np.float64]  # (G,)
    origin: NDArray[np.float64]  # (2,) m
    rotation: NDArray[np.float64]  # (2, 2), columns: frame axes in world coordinates


def _rotation(vx: float, vy: float) -> NDArray:
    """The frame's rotation for a mean velocity (m/s): x axis along it, world axes below the heading speed."""
    if math.hypot(vx, vy) >= feat.MIN_HEADING_SPEED_MPS:
        ang = math.atan2(vy, vx)
        c, s = math.cos(ang), math.sin(ang)
    else:
        c, s = 1.0, 0.0
    return np.array([[c, -s], [s, c]])


def _a_hat(pos: NDArray, comm_range_m: float) -> NDArray:
    """D^-1/2 (A + I) D^-1/2: the pairs within comm range, the diagonal included (distance 0)."""
    x, y = pos[:, 0], pos[:, 1]
    dx, dy = x[:, None] - x, y[:, None] - y
    a = (dx * dx + dy * dy <= comm_range_m * comm_range_m) * 1.0
    inv = 1.0 / np.sqrt(a.sum(axis=1))
    a *= inv[:, None]
    a *= inv
    return a


def graph_one(pos: NDArray, vel: NDArray, p: NDArray, dpdt: NDArray, window_packets: int | None,
              comm_range_m: float) -> OneGraph:
    """The graph of one snapshot: pos/vel (N, 2) m and m/s, p/dpdt (N,); ``window_packets``
    0/None for non-window P. Same values as ``build_features`` (which casts to float32)."""
    n = pos.shape[0]
    vx, vy = (vel.sum(axis=0) * (1.0 / n)).tolist()
    rot = _rotation(vx, vy)
    origin = pos.sum(axis=0) * (1.0 / n)
    xy = (pos - origin) @ rot * (1.0 / feat.LENGTH_SCALE_M)
    floor = 0.5 / window_packets if window_packets else feat.P_FLOOR_EXACT
    pf = np.maximum(p, floor)
    lnp = np.log(pf) * (1.0 / feat.LNP_SCALE)
    ln_floor = math.log(floor) / feat.LNP_SCALE
    clip = feat.DLNP_CLIP
    nodes = np.empty((n, 9))
    nodes[:, 0:2] = xy
    nodes[:, 2:4] = vel @ rot * (1.0 / feat.SPEED_SCALE_MPS)
    nodes[:, 4] = lnp
    nodes[:, 5] = p <= 0
    nodes[:, 6] = np.minimum(np.maximum(dpdt / pf, -clip), clip)
    nodes[:, 7] = np.minimum(np.maximum(dpdt * feat.DPDT_SCALE, -clip), clip)
    nodes[:, 8] = ln_floor
    # swarm level: the ridge fit ln P ~ a + g . xy (xy is centred), with its 2x2 solve by hand
    mean_l = float(lnp.sum()) / n
    (sxx, sxy), (_, syy) = (xy.T @ xy).tolist()
    bx, by = (xy.T @ (lnp - mean_l)).tolist()
    rxx, ryy = sxx + feat.GRADIENT_RIDGE, syy + feat.GRADIENT_RIDGE
    det = rxx * ryy - sxy * sxy
    glob = np.array([
        math.log(n) / _LN100, math.sqrt((sxx + syy) / n), math.hypot(vx, vy) / feat.SPEED_SCALE_MPS, ln_floor,
        comm_range_m / feat.LENGTH_SCALE_M, mean_l, (ryy * bx - sxy * by) / det, (rxx * by - sxy * bx) / det,
    ])
    return OneGraph(nodes, _a_hat(pos, comm_range_m), glob, origin, rot)


def _linear(module: object) -> tuple[NDArray, NDArray]:
    """(W^T (in, out), b (out,)) of a torch ``nn.Linear`` as float64."""
    w = module.weight.detach().double().numpy()  # type: ignore[attr-defined]
    b = module.bias.detach().double().numpy()  # type: ignore[attr-defined]
    return np.ascontiguousarray(w.T), b.copy()


class NumpyGcn:
    """``JammerGcn``'s forward pass for one graph (N nodes), float64, weights copied once."""

    def __init__(self, cfg: GcnConfig, encoder: list[tuple[NDArray, NDArray]],
                 convs: list[tuple[NDArray, NDArray]], head: list[tuple[NDArray, NDArray]]) -> None:
        self.cfg = cfg
        self.encoder, self.convs, self.head = encoder, convs, head

    @classmethod
    def from_torch(cls, model: JammerGcn) -> "NumpyGcn":
        """Copy the weights of a (trained) torch model."""
        cfg = model.cfg
        enc = [_linear(model.encode[0]), _linear(model.encode[2])] if cfg.encoder else [_linear(model.encode)]
        convs = [_linear(c.lin) for c in model.convs]
        head = [_linear(model.head[i]) for i in (0, 2, 4)]
        return cls(cfg, enc, convs, head)

    def forward(self, g: OneGraph) -> NDArray[np.float64]:
        """Raw head output (7,) for one graph, as ``JammerGcn.forward`` gives for it."""
        h = g.nodes @ self.encoder[0][0] + self.encoder[0][1]
        if len(self.encoder) == 2:
            h = np.maximum(h, 0.0) @ self.encoder[1][0] + self.encoder[1][1]
        for w, b in self.convs:
            out = np.maximum(g.a_hat @ (h @ w + b), 0.0)
            h = h + out if self.cfg.residual else out
        parts = [h.sum(axis=0) * (1.0 / h.shape[0])]
        if self.cfg.readout == "meanmax":
            parts.append(h.max(axis=0))
        if self.cfg.use_globals:
            parts.append(g.globals)
        x = np.concatenate(parts)
        (w0, b0), (w1, b1), (w2, b2) = self.head
        x = np.maximum(x @ w0 + b0, 0.0)
        x = np.maximum(x @ w1 + b1, 0.0)
        return x @ w2 + b2
