"""Fit the snapshot posterior's region scale (``models.estimator.region_scale``) and its near
blend (``models.estimator.gcn_posterior.near_blend``) on a calibration split and write
``models/weights/posterior_calibration.json``.

The near blend first (``fit_blend``): on the split's training-distribution swarms, the
candidate (the GCN's share, the gate's range) whose answers have the lowest worst median
error over least squares' on the same cases, each band over issue 17's target (0.90x
within 30 m, 0.75x at 30-60 m), kept only where it beats no blend by ``BLEND_MIN_GAIN``.
The region scale is fitted on the answers before the blend (``Parts.raw``): the blend moves
the answer afterwards and widens that region to hold it (``gcn_posterior.holding_both``).

For every calibration case the scale it needs is measured: the smallest ``c`` that puts the
truth inside the stated 90 % region ``c * cov + extra`` (``extra``: the mirror image's and the
range-strength ridge's terms; position: Mahalanobis d2 <= 4.605; ln r_tau: |z| <= 1.645). Then
``ln c`` is regressed on the estimator's own features (``region_scale.features``) by quantile
regression (pinball loss, full-batch L-BFGS in torch), one model per noise key.

Group-conditional: a quantile regression at 90 % holds 90 % on average over cases with like
features, but near and far jammers can look alike (a far strong jammer and a near weak one),
and then the far ones are under-covered and the near over-covered. So the calibration split
is cut into groups by its truth (its world, and the true distance in ``DISTANCE_EDGES_M``;
the truth is used only here, never as a feature) and each group's quantile level is moved,
round by round, until every group's coverage on the split is 90 % as nearly as one linear
model allows (``group_fit``).

The calibration split (``CALIBRATION_SEED``; ``antijam eval`` uses seeds 1-3, its tracker
101-103, its out-of-distribution sets 201-209) is the GCN's training distribution
(``models.lab.dataset.FlightConfig``: 3-16 vehicles in triangles and grids) plus worlds of
milder misspecification than the out-of-distribution sets (``CAL_WORLDS``: shadowing of ln P
sd 0.15 and 0.2 against their 0.3, danger radii 30-55 m against 40-80 m, six in a line 12-18 m
apart against eight 18-26 m apart), so that the scale has seen what the dispersion and the
conflict statistic look like when the model is wrong, and the evaluation's sets remain a step
beyond it.

    python -m models.lab.posterior_calibration [--cases 6000] [--out FILE]
"""
from __future__ import annotations

import argparse
import json
import sys
from dataclasses import dataclass, replace
from pathlib import Path

import numpy as np
from numpy.typing import NDArray

from models.estimator import region_scale
from models.estimator.baselines import informative, least_squares
from models.estimator.gcn_posterior import noise_key
from models.estimator.likelihood import NoiseModel, r_tau_from_s, s_from_r_tau
from models.estimator.snapshot_estimator import SnapshotEstimator
from models.lab.crb import CHI2_2_90
from models.lab.dataset import FlightConfig, sample_snapshots, with_vehicles

CALIBRATION_SEED = 50
NOISES = (NoiseModel("window", 20), NoiseModel("window", 100), NoiseModel("lognormal", 100, 0.1))
Z90 = 1.6448536269514722
QUANTILE = 0.9
# Swarms of the calibration split: (vehicles, formation, share of the cases).
SWARMS: tuple[tuple[int, str, float], ...] = ((6, "triangle", 0.6), (3, "triangle", 0.1), (10, "triangle", 0.15),
                                              (16, "grid", 0.15))
# The misspecified worlds of the split: (cases a noise model, changes to ``FlightConfig``).
CAL_WORLDS: tuple[tuple[int, dict], ...] = (
    (1500, {"shadowing_log_std": 0.15}), (1500, {"shadowing_log_std": 0.2}), (1500, {"r_tau_m": (30.0, 55.0)}),
    (1500, {"formation": "line", "spacing_m": (12.0, 18.0)}),
)
# Groups by true distance (m) within each world of the split.
DISTANCE_EDGES_M = (20.0, 30.0, 45.0, 60.0, 80.0, 100.0, 140.0)
# Ridge penalty on the non-bias coefficients (per case): keeps a feature the split barely varies
# from taking a large weight.
RIDGE = 1e-3
# Rounds of ``group_fit``, its step on a group's quantile level, the levels' range, the
# cases a group needs for a level of its own (smaller ones keep the common level).
GROUP_ROUNDS, GROUP_STEP, LEVELS, GROUP_MIN = 12, 0.8, (0.5, 0.995), 60
# The features' range the scale trusts: these quantiles of the split.
CLIP_QUANTILES = (0.005, 0.995)
# The near blend's candidates (``gcn_posterior.near_blend``): the GCN's share of the blended
# answer, the likelihood fit's range (m) where the gate is 1/2, its width (m); the bands
# (true distance, m) whose median errors over least squares' the choice minimises, each
# over its issue 17 target (0.90x within 30 m, 0.75x at 30-60 m).
BLEND_SHARES = (0.0, 0.1, 0.2, 0.3, 0.4, 0.5, 0.6, 0.7)
BLEND_RANGES_M = (15.0, 20.0, 25.0, 30.0, 35.0, 40.0)
BLEND_WIDTH_M = 3.0
BLEND_BANDS_M = ((0.0, 30.0, 0.90), (30.0, 60.0, 0.75))
# A blend is kept only where it lowers the score by this much (less is the split's noise).
BLEND_MIN_GAIN = 0.01


@dataclass
class Cases:
    """Per-case features (B, F) and needed ln scales (B,), position and ln r_tau, the true
    distance (B,) and the case's group (B,) (truth: for the fit's groups, never a feature)."""

    f: NDArray
    need_pos: NDArray
    need_s: NDArray
    distance_m: NDArray
    group: NDArray


def needed_ln_scale(err: NDArray, cov: NDArray, extra: NDArray, iters: int = 40) -> NDArray:
    """The smallest ln c (B,) with err (B, 2) inside the 90 % region of c cov + extra (B, 2, 2)."""
    lo, hi = np.full(len(err), -12.0), np.full(len(err), 16.0)
    for _ in range(iters):
        mid = 0.5 * (lo + hi)
        m = np.exp(mid)[:, None, None] * cov + extra + np.eye(2) * 1e-12
        d2 = np.einsum("bi,bi->b", err, np.linalg.solve(m, err[..., None])[..., 0])
        inside = d2 <= CHI2_2_90
        hi = np.where(inside, mid, hi)
        lo = np.where(inside, lo, mid)
    return hi


def collect(est: SnapshotEstimator, noise: NoiseModel, cases: int, seed: int, cfg: FlightConfig, world: int = 0) -> Cases:
    """The informative cases of ``cases`` snapshots drawn with ``cfg`` from ``seed`` (``world``:
    the group's first part)."""
    ss = sample_snapshots(cases, seed, cfg)
    parts = est.posterior_parts(ss.positions, ss.velocities, ss.p, ss.dpdt, noise, ss.p_tau, ss.k, ss.comm_range_m)
    if parts is None:
        raise SystemExit("the GCN's weights do not load: nothing to calibrate")
    mean, cov, ridge, mirror = parts.raw()
    inf = informative(ss.p)
    truth = np.concatenate([ss.jammer[:, :2], s_from_r_tau(ss.r_tau, ss.p_tau, ss.k)[:, None]], axis=1)
    e = (mean - truth)[inf]
    cov, ridge, mirror = cov[inf], ridge[inf], mirror[inf]
    need_pos = needed_ln_scale(e[:, :2], cov[:, :2, :2], ridge[:, :2, :2] + mirror[:, :2, :2])
    need_s = 2.0 * np.log(np.maximum(np.abs(e[:, 2]) / np.sqrt(np.maximum(cov[:, 2, 2], 1e-300)), 1e-6) / Z90)
    d = ss.distance_m[inf]
    return Cases(parts.features(mean, parts.raw()[1])[inf], need_pos, need_s, d,
                 world * 100 + np.digitize(d, DISTANCE_EDGES_M))


def split(est: SnapshotEstimator, noise: NoiseModel, cases: int, seed: int = CALIBRATION_SEED) -> Cases:
    """The calibration split of one noise model: ``SWARMS`` in their shares, then ``CAL_WORLDS``
    (``cases``: the training distribution's; the worlds add theirs)."""
    base = FlightConfig(noise_kind=noise.kind, window_packets=noise.window_packets, lognormal_sigma=noise.lognormal_sigma)
    parts = [collect(est, noise, max(int(cases * share), 50), seed + 10 * j, with_vehicles(base, n, form), j)
             for j, (n, form, share) in enumerate(SWARMS)]
    parts += [collect(est, noise, m, seed + 50 + j, replace(base, **changes), len(SWARMS) + j)
              for j, (m, changes) in enumerate(CAL_WORLDS)]
    return Cases(*(np.concatenate([getattr(c, k) for c in parts]) for k in ("f", "need_pos", "need_s", "distance_m", "group")))


def quantile_fit(f: NDArray, y: NDArray, q: float | NDArray = QUANTILE, ridge: float = RIDGE) -> NDArray:
    """Coefficients b (F,) of the ``q`` quantile of y given f (pinball loss, smoothed at 1e-3,
    plus a ridge on all but the bias), standardised features inside; ``q`` may be per case."""
    import torch

    mu, sd = f.mean(axis=0), f.std(axis=0)
    mu[0], sd[0] = 0.0, 1.0
    sd[sd < 1e-9] = 1.0
    x = torch.tensor((f - mu) / sd, dtype=torch.float64)
    t = torch.tensor(y, dtype=torch.float64)
    qq = torch.tensor(np.broadcast_to(np.asarray(q, dtype=float), y.shape).copy(), dtype=torch.float64)
    b = torch.zeros(f.shape[1], dtype=torch.float64, requires_grad=True)
    with torch.no_grad():
        b[0] = float(np.quantile(y, QUANTILE))
    opt = torch.optim.LBFGS([b], lr=1.0, max_iter=500, tolerance_grad=1e-10, tolerance_change=1e-12,
                            line_search_fn="strong_wolfe")
    eps = 1e-3

    def loss() -> torch.Tensor:
        opt.zero_grad()
        r = t - x @ b
        smooth = torch.where(r.abs() < eps, r * r / (2 * eps) + eps / 2, r.abs())  # Huberised |r|
        pin = 0.5 * smooth + (qq - 0.5) * r
        val = pin.mean() + ridge * (b[1:] ** 2).sum()
        val.backward()
        return val

    for _ in range(3):
        opt.step(loss)
    coef = b.detach().numpy() / sd
    coef[0] = b.detach().numpy()[0] - float(np.sum(coef[1:] * mu[1:]))
    return coef


def group_fit(f: NDArray, y: NDArray, group: NDArray, target: float = QUANTILE) -> NDArray:
    """``quantile_fit`` whose per-group quantile levels are raised, round by round, for every
    group of the split (of ``GROUP_MIN`` cases or more) that holds less than ``target`` of its
    cases. Only raised: where two groups look alike to the features, a level lowered for the
    one would undo the other's (the fit answers their average level), so the one that needs
    more gets it and the other is covered more than it needs (the safe side)."""
    ids = [g for g in np.unique(group) if np.sum(group == g) >= GROUP_MIN]
    q = np.full(len(y), target)
    b = quantile_fit(f, y, q)
    for _ in range(GROUP_ROUNDS):
        ok = y <= f @ b
        for g in ids:
            sel = group == g
            q[sel] += GROUP_STEP * max(target - float(ok[sel].mean()), 0.0)
        q = np.clip(q, *LEVELS)
        b = quantile_fit(f, y, q)
    return b


@dataclass
class BlendCases:
    """The unblended posterior's parts on the split's training-distribution swarms (``SWARMS``),
    the truth, least squares' errors, the true distance (informative cases only)."""

    th_map: NDArray
    th_gcn: NDArray
    th_ml: NDArray
    w: NDArray
    centre: NDArray
    truth: NDArray  # (B, 3): x, y, r_tau
    ls_err: NDArray  # (B, 2): position, r_tau
    distance_m: NDArray
    p_tau: float
    k: float


def blend_cases(est: SnapshotEstimator, noise: NoiseModel, cases: int, seed: int) -> BlendCases:
    """``BlendCases`` of ``SWARMS`` in their shares (the split's seeds; ``Parts.th_map`` is the MAP before the blend)."""
    base = FlightConfig(noise_kind=noise.kind, window_packets=noise.window_packets, lognormal_sigma=noise.lognormal_sigma)
    cols: dict[str, list] = {n: [] for n in ("th_map", "th_gcn", "th_ml", "w", "centre", "truth", "ls_err", "distance_m")}
    for j, (n, form, share) in enumerate(SWARMS):
        ss = sample_snapshots(max(int(cases * share), 50), seed + 10 * j, with_vehicles(base, n, form))
        parts = est.posterior_parts(ss.positions, ss.velocities, ss.p, ss.dpdt, noise, ss.p_tau, ss.k, ss.comm_range_m)
        assert parts is not None and parts.th_gcn is not None
        ls, _ = least_squares(ss.positions, ss.p, noise, ss.p_tau, ss.k)
        inf = informative(ss.p)
        truth = np.concatenate([ss.jammer[:, :2], ss.r_tau[:, None]], axis=1)
        ls_err = np.stack([np.linalg.norm(ls[:, :2] - truth[:, :2], axis=1),
                           np.abs(r_tau_from_s(ls[:, 2], ss.p_tau, ss.k) - ss.r_tau)], axis=1)
        for name, arr in (("th_map", parts.th_map), ("th_gcn", parts.th_gcn), ("th_ml", parts.th_ml), ("w", parts.w),
                          ("centre", parts.centre), ("truth", truth), ("ls_err", ls_err), ("distance_m", ss.distance_m)):
            cols[name].append(arr[inf])
    return BlendCases(*(np.concatenate(cols[n]) for n in cols), p_tau=ss.p_tau, k=ss.k)  # type: ignore[arg-type]


def blend_score(c: BlendCases, params: tuple[float, float, float] | None) -> float:
    """The worst (plus a tenth of the mean) over ``BLEND_BANDS_M`` x (position, r_tau) of the
    blended posterior's median error over least squares', over the band's target (``params``:
    None for no blend)."""
    th = c.th_map
    if params is not None:
        a, r0, width = params
        g = 1.0 / (1.0 + np.exp(np.clip((np.linalg.norm(c.th_ml[:, :2] - c.centre, axis=1) - r0) / width, -50, 50)))
        th = th + g[:, None] * (a * c.th_gcn + (1.0 - a) * c.th_ml - th)
    ans = c.w[:, None] * th + (1.0 - c.w[:, None]) * c.th_ml
    err = np.stack([np.linalg.norm(ans[:, :2] - c.truth[:, :2], axis=1),
                    np.abs(r_tau_from_s(ans[:, 2], c.p_tau, c.k) - c.truth[:, 2])], axis=1)
    ratios = []
    for lo, hi, target in BLEND_BANDS_M:
        sel = (c.distance_m >= lo) & (c.distance_m < hi)
        ratios += list(np.median(err[sel], axis=0) / np.median(c.ls_err[sel], axis=0) / target)
    return max(ratios) + 0.1 * float(np.mean(ratios))


def fit_blend(c: BlendCases) -> tuple[tuple[float, float, float] | None, float, float]:
    """The near blend with the lowest ``blend_score`` of the candidates, None (no blend) unless
    it beats no blend by ``BLEND_MIN_GAIN``: (its parameters, its score, no blend's score)."""
    best, none_score = None, blend_score(c, None)
    score = none_score
    for a in BLEND_SHARES:
        for r0 in BLEND_RANGES_M:
            s = blend_score(c, (a, r0, BLEND_WIDTH_M))
            if s < score - 1e-9 and s < none_score - BLEND_MIN_GAIN:
                best, score = (a, r0, BLEND_WIDTH_M), s
    return best, score, none_score


def fit_all(cases: int = 6000, seed: int = CALIBRATION_SEED, log=print) -> dict:
    """The calibration file's content: per noise key, both coefficient vectors."""
    est = SnapshotEstimator()
    if not est.has_gcn:
        raise SystemExit("the GCN's weights do not load: nothing to calibrate")
    models: dict[str, dict] = {}
    blends: dict[str, tuple[float, float, float]] = {}
    for i, noise in enumerate(NOISES):
        blend, score, none_score = fit_blend(blend_cases(est, noise, cases, seed + 100 * i))
        log(f"{noise_key(noise)}: near blend {blend} (score {score:.3f}; without {none_score:.3f})")
        if blend is not None:
            blends[noise_key(noise)] = blend
        c = split(est, noise, cases, seed + 100 * i)  # the region before the blend (``Parts.raw``)
        low, high = np.quantile(c.f, CLIP_QUANTILES[0], axis=0), np.quantile(c.f, CLIP_QUANTILES[1], axis=0)
        f = np.clip(c.f, low, high)
        b_pos, b_s = group_fit(f, c.need_pos, c.group), group_fit(f, c.need_s, c.group)
        models[noise_key(noise)] = {name: [round(float(v), 6) for v in arr] for name, arr in
                                    (("position", b_pos), ("ln_r_tau", b_s), ("low", low), ("high", high))}
        if blend is not None:
            models[noise_key(noise)]["near_blend"] = {"gcn_share": blend[0], "range_m": blend[1], "width_m": blend[2]}
        ok = c.need_pos <= f @ b_pos
        worst = min(float(ok[c.group == g].mean()) for g in np.unique(c.group))
        log(f"{noise_key(noise)}: {len(c.f)} cases; in the region on the split: position {100 * ok.mean():.1f}% "
            f"(worst group {100 * worst:.1f}%), ln r_tau {100 * np.mean(c.need_s <= f @ b_s):.1f}%")
    return {"features": list(region_scale.FEATURES), "quantile": QUANTILE, "seed": seed, "cases_per_noise": cases,
            "worlds": [dict(changes, cases=m) for m, changes in CAL_WORLDS], "models": models}


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--cases", type=int, default=6000, help="calibration snapshots per noise model")
    ap.add_argument("--seed", type=int, default=CALIBRATION_SEED)
    ap.add_argument("--out", type=Path, default=region_scale.CALIBRATION_FILE)
    args = ap.parse_args()
    import torch

    torch.set_num_threads(1)
    data = fit_all(args.cases, args.seed, log=lambda m: print(m, file=sys.stderr))
    args.out.write_text(json.dumps(data, indent=1) + "\n", encoding="utf-8")
    print(f"wrote {args.out}", file=sys.stderr)


if __name__ == "__main__":
    main()
