"""The learned scale of the snapshot posterior's stated region (issue 17: "its stated 90 %
region holds the truth 85-95 % of the time in every band").

Why: the posterior's Laplace covariance is the right shape but the wrong size, and by how
much depends on the case. The GCN's answer and the likelihood come from the same
measurements (their product counts the data twice: too narrow); a snapshot far from the
jammer constrains the fit weakly and its posterior is skewed (the Gaussian region too
narrow on the far side); close to the jammer the heavy-tailed prior and the mirror term
overshoot (too wide). A single factor, or one per band, cannot be right everywhere, and
the band (the true distance) is exactly what the estimator does not know.

How: the stated covariance is ``c(f)`` times the posterior's (the mirror image's term is
added after, unscaled), where ``ln c(f) = f . b`` is linear in features the estimator
itself sees (``features``: its estimated range and stated spread, the loudest and mean
measured P, the dispersion, the prior's weight and conflict, the mirror probability, the
swarm's size and spread). ``b`` is the conditional 90 % quantile of the scale each case
needs (quantile regression: pinball loss), fitted per noise model on a calibration split
that the evaluation never uses (``python -m models.lab.posterior_calibration``, which writes
``models/weights/posterior_calibration.json``). A quantile regression holds its coverage
conditional on the features, so on any set of cases the features tell apart, such as
near and far; the scale of ln r_tau's variance is fitted the same way.
"""
from __future__ import annotations

import json
import math
from functools import lru_cache
from typing import Any
from pathlib import Path

import numpy as np
from numpy.typing import NDArray

CALIBRATION_FILE = Path(__file__).resolve().parent.parent / "weights" / "posterior_calibration.json"
FEATURES = ("bias", "ln range", "ln std", "ln range x ln std", "-s", "loudest P", "mean P", "lossy share",
            "ln dispersion", "prior weight", "ln(1 + conflict)", "mirror", "ln spread", "ln N", "ln ridge std")
# ln c is clipped to this range: a model applied far outside its data must not collapse the region.
LN_SCALE_MIN, LN_SCALE_MAX = -3.0, 7.0
# A vehicle "measured loss" (the lossy share) above this P.
LOSSY_P = 0.02


def features(theta: NDArray, cov: NDArray, pos: NDArray, pm: NDArray, phi: NDArray, w: NDArray, d2: NDArray,
             p_mirror: NDArray, ridge: NDArray) -> NDArray:
    """The scale's inputs (B, len(FEATURES)) for answers ``theta`` (B, 3) with covariance ``cov``
    (B, 3, 3) from vehicles ``pos`` (B, N, 2) measuring ``pm`` (B, N) (-s = ln r_tau less a constant)."""
    centre = pos.mean(axis=1)
    ln_range = np.log(np.maximum(np.linalg.norm(theta[:, :2] - centre, axis=1), 1.0))
    ln_std = 0.5 * np.log(np.maximum(cov[:, 0, 0] + cov[:, 1, 1], 1e-6))
    spread = np.sqrt(np.mean(np.sum((pos - centre[:, None, :]) ** 2, axis=-1), axis=1))
    n = pos.shape[1]
    return np.stack([
        np.ones(len(theta)), ln_range, ln_std, ln_range * ln_std, -theta[:, 2], np.max(pm, axis=1), np.mean(pm, axis=1),
        np.mean(pm > LOSSY_P, axis=1), np.log(np.maximum(phi, 1.0)), w, np.log1p(np.maximum(d2, 0.0)), p_mirror,
        np.log(np.maximum(spread, 1.0)), np.full(len(theta), math.log(max(n, 1))),
        0.5 * np.log(np.maximum(ridge[:, 0, 0] + ridge[:, 1, 1], 1e-2)),
    ], axis=1)


def _read(path: str) -> dict[str, Any] | None:
    """The calibration file's JSON, or None when it is missing or unreadable."""
    try:
        return json.loads(Path(path).read_text(encoding="utf-8"))
    except (OSError, ValueError):
        return None


@lru_cache(maxsize=4)
def load(path: str = str(CALIBRATION_FILE)) -> dict[str, tuple[NDArray, ...]]:
    """Per noise key: (position coefficients, ln r_tau coefficients, the features' lowest and
    highest values on the calibration split); {} when the file is missing or was fitted on
    other features (the region is then the posterior's, unscaled)."""
    data = _read(path)
    if data is None or tuple(data.get("features", ())) != FEATURES:
        return {}
    return {key: tuple(np.asarray(v[name], float) for name in ("position", "ln_r_tau", "low", "high"))
            for key, v in data["models"].items()}


# The near blend's parameters per noise key, in place of the calibration file's when not None
# (``models.lab.posterior_calibration`` fits the blend with it off, then the scale with the fit).
BLEND_OVERRIDE: dict[str, tuple[float, float, float]] | None = None


def blend(key: str) -> tuple[float, float, float] | None:
    """The near blend of noise ``key`` (``gcn_posterior.near_blend``): (the GCN's share of the
    blended answer, the likelihood fit's range (m) where the gate is 1/2, the gate's width (m));
    None where the calibration has none for ``key`` (no blend)."""
    if BLEND_OVERRIDE is not None:
        return BLEND_OVERRIDE.get(key)
    return _blend_file(str(CALIBRATION_FILE)).get(key)


@lru_cache(maxsize=4)
def _blend_file(path: str) -> dict[str, tuple[float, float, float]]:
    data = _read(path)
    out: dict[str, tuple[float, float, float]] = {}
    for key, v in (data or {}).get("models", {}).items():
        b = v.get("near_blend")
        if b:
            out[key] = (float(b["gcn_share"]), float(b["range_m"]), float(b["width_m"]))
    return out


def scales(key: str, f: NDArray) -> tuple[NDArray, NDArray]:
    """(position scale, ln r_tau scale) (B,) for features ``f`` under noise ``key``; ones when the
    calibration is not there. Features are clipped to the calibration split's range: a linear
    model must not extrapolate into cases it never saw."""
    model = load().get(key)
    if model is None:
        return np.ones(len(f)), np.ones(len(f))
    b_pos, b_s, low, high = model
    f = np.clip(f, low, high)
    return (np.exp(np.clip(f @ b_pos, LN_SCALE_MIN, LN_SCALE_MAX)),
            np.exp(np.clip(f @ b_s, LN_SCALE_MIN, LN_SCALE_MAX)))


def region_one(key: str, f: list[float], cov: NDArray) -> NDArray:
    """``apply(cov, *scales(key, f))`` for one answer (features ``f``, cov (3, 3)): the
    one-snapshot path, without the batch axis (the ridge's moment is the caller's to add)."""
    model = _one(key)
    if model is None:
        return cov.copy()
    both, low, high = model
    z = (np.minimum(np.maximum(f, low), high) @ both).tolist()
    c_pos = math.exp(min(max(z[0], LN_SCALE_MIN), LN_SCALE_MAX))
    c_s = math.exp(min(max(z[1], LN_SCALE_MIN), LN_SCALE_MAX))
    rp, rs = math.sqrt(c_pos), math.sqrt(c_s)
    root = np.array([rp, rp, rs])
    return cov * root[:, None] * root[None, :]


@lru_cache(maxsize=8)
def _one(key: str) -> tuple[NDArray, NDArray, NDArray] | None:
    """(the two coefficient vectors as one (F, 2) matrix, low, high) of ``key``; None without."""
    model = load().get(key)
    if model is None:
        return None
    b_pos, b_s, low, high = model
    return np.stack([b_pos, b_s], axis=1), low, high


def apply(cov: NDArray, c_pos: NDArray, c_s: NDArray) -> NDArray:
    """``cov`` (B, 3, 3) with its position block scaled by ``c_pos`` and ln r_tau's by ``c_s``."""
    root = np.sqrt(np.stack([c_pos, c_pos, c_s], axis=1))
    return cov * root[:, :, None] * root[:, None, :]


def region(key: str, f: NDArray, cov: NDArray, ridge: NDArray) -> NDArray:
    """The stated covariance (B, 3, 3) before the mirror term: ``cov`` scaled (``apply``) plus the
    ridge's moment, unscaled. Every scale of the ridge fitted on the calibration split narrowed
    it where the GCN's training applies, and with it where it does not (a far strong jammer
    reads like a near weak one): the ridge is what covers those, so no fit may narrow it."""
    c_pos, c_s = scales(key, f)
    return apply(cov, c_pos, c_s) + ridge
