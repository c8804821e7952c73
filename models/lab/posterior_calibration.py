"""The calibration factors of the snapshot posterior (``models.estimator.gcn_posterior.CALIBRATION``).

Why: the GCN's answer and the likelihood come from the same measurements, so their product
counts the data twice and its Laplace covariance is too narrow; the likelihood fit's own
inverse Fisher information is too narrow where a snapshot constrains it weakly. Each part's
covariance gets a factor per noise model and per estimated range (the range is what the
estimator knows; the evaluation's bands are by the true one), chosen so that 90% of the
truths of a tuning set fall inside the stated 90% region (never below 1: a factor only
widens) (position: Mahalanobis d2 <=
4.605; s = ln beta: |z| <= 1.645).

The tuning set is seed 50 (``antijam eval`` uses seeds 1-3, its tracker 101-103, its
out-of-distribution set 201-209): ``python -m models.lab.posterior_calibration`` prints the
table to paste into ``gcn_posterior.py``.
"""
from __future__ import annotations

import argparse

import numpy as np
from numpy.typing import NDArray

from models.estimator.baselines import informative
from models.estimator.gcn_posterior import CAL_RANGES_M, Parts, noise_key
from models.estimator.likelihood import NoiseModel, s_from_r_tau
from models.estimator.snapshot_estimator import SnapshotEstimator
from models.lab.crb import CHI2_2_90
from models.lab.dataset import FlightConfig, sample_snapshots

TUNING_SEED = 50
NOISES = (NoiseModel("window", 20), NoiseModel("window", 100), NoiseModel("lognormal", 100, 0.1))
Z90 = 1.6448536269514722


def factors(theta: NDArray, cov: NDArray, centre: NDArray, truth: NDArray) -> tuple[tuple[float, float], ...]:
    """(position, s) factors per range bin that put 90% of ``truth`` (B, 3) inside the region."""
    e = theta - truth
    d2 = np.einsum("bi,bi->b", e[:, :2], np.linalg.solve(cov[:, :2, :2], e[:, :2, None])[..., 0])
    z = np.abs(e[:, 2]) / np.sqrt(np.maximum(cov[:, 2, 2], 1e-300))
    bins = np.digitize(np.linalg.norm(theta[:, :2] - centre, axis=1), CAL_RANGES_M)
    out = []
    for b in range(len(CAL_RANGES_M) + 1):
        sel = bins == b
        if sel.sum() < 30:  # too few to measure: no correction
            out.append((1.0, 1.0))
            continue
        pos_f = float(np.quantile(d2[sel], 0.9) / CHI2_2_90)
        s_f = float((np.quantile(z[sel], 0.9) / Z90) ** 2)
        out.append((round(max(pos_f, 1.0), 2), round(max(s_f, 1.0), 2)))  # only ever widen
    return tuple(out)


def table(cases: int = 3000, seed: int = TUNING_SEED) -> dict[str, dict[str, tuple[tuple[float, float], ...]]]:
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
        c = parts.centre[inf]
        out[noise_key(noise)] = {"map": factors(parts.th_map[inf], parts.cov_map[inf], c, truth),
                                 "ml": factors(parts.th_ml[inf], parts.cov_ml[inf], c, truth)}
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
            print(f"        {part!r}: {rows!r},")
        print("    },")


if __name__ == "__main__":
    main()
