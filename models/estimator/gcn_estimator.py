"""The GCN as an estimator: Snapshot(s) in, Estimate(s) out, with the shipped weights by default.

``GcnEstimator.load()`` reads ``models/weights/gcn.pt`` (state dict and ``GcnConfig``)
and ``models/weights/gcn.json`` (metadata: feature version, normalisation constants,
training settings, calibration, the commit that trained them) and refuses weights
made for other features with one line (``WeightsMismatch``).

Four ways in: ``estimate(snapshot)``, ``estimate_batch(snapshots)`` (any sizes, padded),
``estimate_arrays(...)`` (a batch of equal-N arrays, no Python per snapshot: the fast
path for ~1,000 snapshots in one call) and ``estimate_one(...)`` (one snapshot's arrays
through the numpy copy of the network, ``models.estimator.gcn_numpy``: the fast path for one).
"""
from __future__ import annotations

import json
import math
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import torch
from numpy.typing import NDArray

from models.estimator import features as feat
from models.estimator.features import FEATURE_VERSION, GraphBatch, build_features, from_snapshots
from models.estimator.gcn import LOG_R_RANGE, LOG_STD_RANGE, LOG_VAR_RANGE, R_REF_M, GcnConfig, JammerGcn
from models.estimator.gcn_numpy import NumpyGcn, graph_one
from models.estimator.snapshot import Estimate, JammerEstimate, Snapshot

WEIGHTS_DIR = Path(__file__).resolve().parents[1] / "weights"
WEIGHTS_FILE, META_FILE = "gcn.pt", "gcn.json"


class WeightsMismatch(ValueError):
    """Weights that do not fit this code (one line: which file, what differs)."""


def normalisation() -> dict[str, float | int | list[str]]:
    """The feature constants the weights were trained with (stored, and checked at load)."""
    return {
        "feature_version": FEATURE_VERSION, "length_scale_m": feat.LENGTH_SCALE_M,
        "speed_scale_mps": feat.SPEED_SCALE_MPS, "lnp_scale": feat.LNP_SCALE, "p_floor_exact": feat.P_FLOOR_EXACT,
        "dlnp_clip": feat.DLNP_CLIP, "dpdt_scale": feat.DPDT_SCALE, "gradient_ridge": feat.GRADIENT_RIDGE,
        "node_features": list(feat.NODE_FEATURES), "global_features": list(feat.GLOBAL_FEATURES),
    }


@dataclass
class BatchOutput:
    """Estimates of B snapshots as arrays (world frame, calibrated)."""

    xy: NDArray[np.float64]  # (B, 2) m
    cov_xy: NDArray[np.float64]  # (B, 2, 2) m^2, calibrated (90% region: d^2 <= 4.605)
    r_tau_m: NDArray[np.float64]  # (B,)
    r_tau_std_m: NDArray[np.float64]  # (B,) calibrated, first-order from ln r_tau
    A: NDArray[np.float64]  # (B,)
    informative: NDArray[np.bool_]  # (B,) False where no vehicle measured any loss


@dataclass
class OneOutput:
    """The estimate of one snapshot (world frame, calibrated): ``BatchOutput``'s row."""

    xy: NDArray[np.float64]  # (2,) m
    cov_xy: NDArray[np.float64]  # (2, 2) m^2
    r_tau_m: float
    r_tau_std_m: float
    A: float
    informative: bool


def save_weights(directory: Path, model: JammerGcn, meta: dict) -> None:
    """Write ``gcn.pt`` and ``gcn.json`` (``meta`` plus the normalisation) into ``directory``."""
    directory.mkdir(parents=True, exist_ok=True)
    torch.save({"config": model.cfg.to_dict(), "state_dict": model.state_dict()}, directory / WEIGHTS_FILE)
    full = {**meta, "normalisation": normalisation(), "model_config": model.cfg.to_dict()}
    (directory / META_FILE).write_text(json.dumps(full, indent=2) + "\n", encoding="utf-8")


def _check_meta(meta: dict, where: Path) -> None:
    want = normalisation()
    got = meta.get("normalisation", {})
    if got.get("feature_version") != FEATURE_VERSION:
        raise WeightsMismatch(
            f"{where}: weights are for feature version {got.get('feature_version')!r}, "
            f"this code builds version {FEATURE_VERSION}; retrain with 'antijam train'"
        )
    diff = [k for k in want if got.get(k) != want[k]]
    if diff:
        raise WeightsMismatch(f"{where}: normalisation differs from the code's in {', '.join(diff)}; retrain with 'antijam train'")


class GcnEstimator:
    """The trained GCN with its calibration; thread-compatible for inference (no state changes)."""

    def __init__(self, model: JammerGcn, meta: dict) -> None:
        self.model = model.eval()
        self.meta = meta
        cal = meta.get("calibration", {})
        self.pos_cov_scale = float(cal.get("pos_cov_scale", 1.0))
        self.r_var_scale = float(cal.get("r_var_scale", 1.0))
        self.numpy_net = NumpyGcn.from_torch(self.model)

    @classmethod
    def load(cls, path: str | Path | None = None) -> "GcnEstimator":
        """Weights from ``path`` (a folder with gcn.pt and gcn.json, or the .pt file); default: shipped."""
        p = Path(path) if path is not None else WEIGHTS_DIR
        is_pt = p.suffix == ".pt"
        folder = p.parent if is_pt else p
        weights = p if is_pt else folder / WEIGHTS_FILE
        meta_path = folder / META_FILE
        if not weights.is_file() or not meta_path.is_file():
            raise WeightsMismatch(f"{folder}: needs {WEIGHTS_FILE} and {META_FILE}; run 'antijam train --out {folder}'")
        meta = json.loads(meta_path.read_text(encoding="utf-8"))
        _check_meta(meta, meta_path)
        blob = torch.load(weights, map_location="cpu", weights_only=True)
        model = JammerGcn(GcnConfig(**blob["config"]))
        model.load_state_dict(blob["state_dict"])
        return cls(model, meta)

    def _run(self, g: GraphBatch, p_tau: NDArray, k: NDArray, p_max: NDArray) -> BatchOutput:
        with torch.inference_mode():
            raw = self.model(torch.from_numpy(g.nodes), torch.from_numpy(g.adjacency),
                             torch.from_numpy(g.mask), torch.from_numpy(g.globals))
        mean, cov, r, log_r_var = _decode(raw.double().numpy())  # numpy: cheaper than torch for small B
        xy, cov = g.frame.to_world(mean, cov * self.pos_cov_scale)
        r_std = r * np.sqrt(np.exp(log_r_var) * self.r_var_scale)
        A = (p_tau / k) ** (1.0 / r)
        return BatchOutput(xy=xy, cov_xy=cov, r_tau_m=r, r_tau_std_m=r_std, A=A, informative=p_max > 0)

    def estimate_arrays(self, positions: NDArray, velocities: NDArray, p: NDArray, dpdt: NDArray,
                        window_packets: NDArray | int | None = None, comm_range_m: float = 20.0,
                        p_tau: float = 0.5, k: float = 1.0) -> BatchOutput:
        """The fast path: B snapshots of N vehicles as arrays (B, N, 2) / (B, N) -> arrays."""
        g = build_features(positions, velocities, p, dpdt, window_packets, comm_range_m)
        return self._run(g, np.asarray(p_tau, dtype=float), np.asarray(k, dtype=float), np.asarray(p).max(axis=1))

    def estimate_one(self, positions: NDArray, velocities: NDArray, p: NDArray, dpdt: NDArray,
                     window_packets: int | None = None, comm_range_m: float = 20.0,
                     p_tau: float = 0.5, k: float = 1.0) -> OneOutput:
        """One snapshot (N >= 1) as float arrays (N, 2) / (N,): ``estimate_arrays``'s answer
        for it, by the numpy network (about 10x less time than torch for six vehicles)."""
        g = graph_one(positions, velocities, p, dpdt, window_packets, comm_range_m)
        raw = self.numpy_net.forward(g)
        l11 = math.exp(min(max(raw[2], LOG_STD_RANGE[0]), LOG_STD_RANGE[1]))
        l22 = math.exp(min(max(raw[4], LOG_STD_RANGE[0]), LOG_STD_RANGE[1]))
        l21 = float(raw[3])
        cov = np.array([[l11 * l11, l11 * l21], [l11 * l21, l21 * l21 + l22 * l22]])
        rot, scale = g.rotation, feat.LENGTH_SCALE_M
        xy = g.origin + rot @ (raw[:2] * scale)
        cov = rot @ cov @ rot.T * (scale * scale * self.pos_cov_scale)
        r = R_REF_M * math.exp(min(max(raw[5], LOG_R_RANGE[0]), LOG_R_RANGE[1]))
        log_r_var = min(max(raw[6], LOG_VAR_RANGE[0]), LOG_VAR_RANGE[1])
        r_std = r * math.sqrt(math.exp(log_r_var) * self.r_var_scale)
        return OneOutput(xy, cov, r, r_std, (p_tau / k) ** (1.0 / r), bool(np.max(p) > 0))

    def estimate_batch(self, snapshots: list[Snapshot]) -> list[Estimate]:
        """One Estimate per snapshot; snapshots may have different N and settings."""
        g = from_snapshots(snapshots)
        p_tau = np.array([s.p_tau for s in snapshots], dtype=float)
        k = np.array([s.k for s in snapshots], dtype=float)
        p_max = np.array([float(np.max(s.p)) if s.n else 0.0 for s in snapshots])
        out = self._run(g, p_tau, k, p_max)
        return [_to_estimate(out, i) for i in range(len(snapshots))]

    def estimate(self, snapshot: Snapshot) -> Estimate:
        """The jammer estimate for one snapshot (``estimate_one``: the numpy network)."""
        s = snapshot
        if s.n == 0:
            raise ValueError("a snapshot needs at least one vehicle")
        o = self.estimate_one(np.asarray(s.positions, dtype=float), np.asarray(s.velocities, dtype=float),
                              np.asarray(s.p, dtype=float), np.asarray(s.dpdt, dtype=float),
                              s.window_packets, s.comm_range_m, s.p_tau, s.k)
        j = JammerEstimate(x=float(o.xy[0]), y=float(o.xy[1]), A=o.A, r_tau_m=o.r_tau_m, cov_xy=o.cov_xy,
                           r_tau_std_m=o.r_tau_std_m)
        return Estimate(jammers=[j], informative=o.informative)


def _decode(raw: NDArray) -> tuple[NDArray, NDArray, NDArray, NDArray]:
    """``models.estimator.gcn.split`` in numpy: mean (B, 2), cov (B, 2, 2), r_tau (B,) m, ln r_tau variance (B,)."""
    l11 = np.exp(np.clip(raw[:, 2], *LOG_STD_RANGE))
    l22 = np.exp(np.clip(raw[:, 4], *LOG_STD_RANGE))
    l21 = raw[:, 3]
    cov = np.empty((raw.shape[0], 2, 2))
    cov[:, 0, 0], cov[:, 0, 1], cov[:, 1, 0], cov[:, 1, 1] = l11**2, l11 * l21, l11 * l21, l21**2 + l22**2
    r = R_REF_M * np.exp(np.clip(raw[:, 5], *LOG_R_RANGE))
    return raw[:, :2], cov, r, np.clip(raw[:, 6], *LOG_VAR_RANGE)


def _to_estimate(out: BatchOutput, i: int) -> Estimate:
    j = JammerEstimate(
        x=float(out.xy[i, 0]), y=float(out.xy[i, 1]), A=float(out.A[i]), r_tau_m=float(out.r_tau_m[i]),
        cov_xy=out.cov_xy[i].copy(), r_tau_std_m=float(out.r_tau_std_m[i]),
    )
    return Estimate(jammers=[j], informative=bool(out.informative[i]))
