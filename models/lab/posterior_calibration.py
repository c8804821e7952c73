"""The calibration factors of the snapshot posterior (``models.estimator.gcn_posterior.CALIBRATION``).

Why: the GCN's answer and the likelihood come from the same measurements, so their product
counts the data twice and its Laplace covariance is too narrow; the likelihood fit's own
inverse Fisher information is too narrow where a snapshot constrains it weakly. Each part's
covariance gets a factor per noise model, per estimated range and per loudest measured P
(``gcn_posterior.calibration_bins``: what the estimator knows; the evaluation's bands are by
the true range), chosen by bisection so that 90% of the truths of a tuning set fall inside
the stated 90% region with the mirror image's term included (position: Mahalanobis
d2 <= 4.605; s = ln beta: |z| <= 1.645). The MAP part's factor may narrow (0.3-100), the
likelihood fit's only widens (``FACTOR_MIN``).

The tuning set is seed 50 (``antijam eval`` uses seeds 1-3, its tracker 101-103, its
out-of-distribution set 201-209): ``python -m models.lab.posterior_calibration`` prints the
table to paste into ``gcn_posterior.py``.
"""
from __future__ import annotations

import argparse

import numpy as np
from numpy.typing import NDArray

from models.estimator.baselines import informative
from models.estimator.gcn_posterior import CAL_LOUDEST_P, CAL_RANGES_M, Parts, calibration_bins, noise_key
from models.estimator.likelihood import NoiseModel, s_from_r_tau
from models.estimator.snapshot_estimator import SnapshotEstimator
from models.lab.crb import inside_region
from models.lab.dataset import FlightConfig, sample_snapshots

TUNING_SEED = 50
NOISES = (NoiseModel("window", 20), NoiseModel("window", 100), NoiseModel("lognormal", 100, 0.1))
Z90 = 1.6448536269514722
# Cases a bin needs for its own factor; the factors' range per part. The MAP part's may
# narrow (the conflict, dispersion and mirror terms widen where they must, and can
# overshoot); the likelihood fit's never does: its inverse Fisher information is already
# the narrowest honest region, and it is the answer exactly where the GCN does not apply.
MIN_CASES, FACTOR_MAX = 60, 100.0
FACTOR_MIN = {"map": 0.3, "ml": 1.0}


def factors(theta: NDArray, cov: NDArray, centre: NDArray, loudest: NDArray, truth: NDArray,
            extra: NDArray, least: float) -> tuple[tuple[tuple[float, float], ...], ...]:
    """(position, s) factors per (range bin, precision bin) (``calibration_bins``; ``loudest``: the
    largest measured P (B, 1)) that put 90% of
    ``truth`` (B, 3) inside the stated region ``factor * cov + extra`` (``extra``: the mirror
    image's term, (B, 3, 3)); a bin with too few cases takes its range bin's, and a range
    bin with too few no factor."""
    e = theta - truth
    z = np.abs(e[:, 2]) / np.sqrt(np.maximum(cov[:, 2, 2], 1e-300))
    r_bin, p_bin = calibration_bins(theta, centre, loudest)
    out = []
    for r in range(len(CAL_RANGES_M) + 1):
        sel = r_bin == r
        pooled = _factor(e[sel], cov[sel], extra[sel], z[sel], (1.0, 1.0), least)
        row = []
        for p in range(len(CAL_LOUDEST_P) + 1):
            both = sel & (p_bin == p)
            row.append(_factor(e[both], cov[both], extra[both], z[both], pooled, least))
        out.append(tuple(row))
    return tuple(out)


def _factor(e: NDArray, cov: NDArray, extra: NDArray, z: NDArray, fallback: tuple[float, float],
            least: float) -> tuple[float, float]:
    """The (position, s) factors that put 90% of these cases inside, or ``fallback`` with too few.
    Position: bisection on the factor (coverage grows with it); s: the quantile of |z|."""
    if e.shape[0] < MIN_CASES:
        return fallback
    lo, hi = np.log(least), np.log(FACTOR_MAX)
    for _ in range(30):
        mid = 0.5 * (lo + hi)
        if np.mean(inside_region(e[:, :2], np.exp(mid) * cov[:, :2, :2] + extra[:, :2, :2])) < 0.9:
            lo = mid
        else:
            hi = mid
    s_f = float(np.clip((np.quantile(z, 0.9) / Z90) ** 2, least, FACTOR_MAX))
    return round(float(np.exp(hi)), 2), round(s_f, 2)


def table(cases: int = 3000, seed: int = TUNING_SEED) -> dict[str, dict[str, tuple[tuple[tuple[float, float], ...], ...]]]:
    """The calibration table measured on ``cases`` snapshots a noise model from ``seed``."""
    est = SnapshotEstimator()
    if not est.has_gcn:
        raise SystemExit("the GCN's weights do not load: nothing to calibrate")
    out = {}
    for i, noise in enumerate(NOISES):
        cfg = FlightConfig(noise_kind=noise.kind, window_packets=noise.window_packets, lognormal_sigma=noise.lognormal_sigma)
        ss = sample_snapshots(cases, seed + i, cfg)
        parts: Parts | None = est.posterior_parts(ss.positions, ss.velocities, ss.p, ss.dpdt, noise, ss.p_tau, ss.k, ss.comm_range_m)
        assert parts is not None
        inf = informative(ss.p)
        truth = np.concatenate([ss.jammer[:, :2], s_from_r_tau(ss.r_tau, ss.p_tau, ss.k)[:, None]], axis=1)[inf]
        c, use = parts.centre[inf], parts.w[inf] > 0.5  # the MAP part where it is the answer
        d, top = parts.mirror[inf], parts.loudest[inf]
        extra = parts.p_mirror[inf][:, None, None] * d[:, :, None] * d[:, None, :]
        out[noise_key(noise)] = {"map": factors(parts.th_map[inf][use], parts.cov_map[inf][use], c[use], top[use], truth[use], extra[use],
                                          FACTOR_MIN["map"]),
                                 "ml": factors(parts.th_ml[inf], parts.cov_ml[inf], c, top, truth, extra, FACTOR_MIN["ml"])}
    return out


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--cases", type=int, default=3000)
    ap.add_argument("--seed", type=int, default=TUNING_SEED)
    args = ap.parse_args()
    import torch

    torch.set_num_threads(1)
    for key, parts in table(args.cases, args.seed).items():
        print(f"    {key!r}: {{")
        for part, rows in parts.items():
            print(f"        {part!r}: (")
            for row in rows:
                print(f"            {row!r},")
            print("        ),")
        print("    },")


if __name__ == "__main__":
    main()
