"""What each addition to the paper's GCN buys, and how fast inference is: measurements, not tests.

    python -m models.lab.ablation [--samples 20000] [--epochs 6]   # the ablation table
    python -m models.lab.ablation --timing                        # inference time, shipped weights
    python -m models.lab.ablation --validate                      # shipped weights on fresh samples

Every variant trains on the same generated data (same seed) and is scored on the same
validation samples: validation loss, median position error by distance band, coverage.
"""
from __future__ import annotations

import argparse
import time
from dataclasses import replace

import numpy as np
import torch

from models.estimator.features import GLOBAL_FEATURES, NODE_FEATURES
from models.estimator.gcn import GcnConfig
from models.lab.training import TrainConfig, Tensors, make_sets, train

PAPER = GcnConfig(layers=2, residual=False, encoder=False, readout="mean", use_globals=False)
VARIANTS: tuple[tuple[str, GcnConfig, tuple[str, ...]], ...] = (
    ("paper: 2 GCN layers, mean readout", PAPER, ()),
    ("+ mean+max readout", replace(PAPER, readout="meanmax"), ()),
    ("+ node encoder, residual", replace(PAPER, readout="meanmax", encoder=True, residual=True), ()),
    ("+ swarm-level features (shipped)", GcnConfig(), ()),
    ("shipped without dP/dt features", GcnConfig(), ("dlnp_dt", "dpdt")),
    ("shipped without the ln P gradient fit", GcnConfig(), ("grad_x", "grad_y")),
    ("shipped with 3 GCN layers", GcnConfig(layers=3), ()),
)


def _drop(sets: list[Tensors], names: tuple[str, ...]) -> list[Tensors]:
    """Copies of ``sets`` with the named node/global features zeroed (the net cannot use them)."""
    out = []
    for t in sets:
        nodes, glob = t.nodes.clone(), t.globals_.clone()
        for n in names:
            if n in NODE_FEATURES:
                nodes[..., NODE_FEATURES.index(n)] = 0.0
            else:
                glob[..., GLOBAL_FEATURES.index(n)] = 0.0
        out.append(replace(t, nodes=nodes, globals_=glob))
    return out


def ablation(samples: int, epochs: int, seed: int = 0) -> list[dict]:
    """Train every variant on one data set; one row of scores each."""
    cfg = TrainConfig(samples=samples, epochs=epochs, seed=seed, threads=1)
    train_sets, val_sets = make_sets(cfg)
    rows = []
    for name, mcfg, dropped in VARIANTS:
        res = train(cfg, mcfg, sets=(_drop(train_sets, dropped), _drop(val_sets, dropped)))
        m = res.metrics
        rows.append({"variant": name, "val_loss": min(res.history["val"]), "s": res.elapsed_s,
                     **{b: m[f"all {b}"]["pos_median_m"] for b in (">100", "60-100", "30-60", "<30")},
                     "r_tau_30_60": m["all 30-60"]["r_tau_median_m"], "cov_30_60": m["all 30-60"]["coverage90_pos"]})
    return rows


def timing(repeats: int = 200) -> dict[str, float]:
    """Median inference time (ms) of the shipped estimator: one 6-vehicle snapshot, a batch of 1,000."""
    from models.lab.dataset import sample_snapshots
    from models.estimator.gcn_estimator import GcnEstimator

    torch.set_num_threads(1)
    est = GcnEstimator.load()
    s = sample_snapshots(1000, seed=5)
    one = s.snapshot(0)
    out = {}
    for name, fn, reps in (
        ("estimate(snapshot) 6 vehicles", lambda: est.estimate(one), repeats),
        ("estimate_arrays 1000 x 6", lambda: est.estimate_arrays(s.positions, s.velocities, s.p, s.dpdt, s.window_packets), 20),
        ("estimate_batch 1000 snapshots", lambda: est.estimate_batch([s.snapshot(i) for i in range(1000)]), 5),
    ):
        fn()
        ts = []
        for _ in range(reps):
            t0 = time.perf_counter()
            fn()
            ts.append(time.perf_counter() - t0)
        out[name] = float(np.median(ts) * 1e3)
    return out


def validation(samples: int = 30000, seed: int = 777) -> dict:
    """The shipped weights on fresh six-vehicle samples (a seed training never used), by band and noise."""
    from models.lab.dataset import sample_snapshots
    from models.estimator.gcn_estimator import GcnEstimator
    from models.lab.training import evaluate, to_tensors

    est = GcnEstimator.load()
    t = to_tensors(sample_snapshots(samples, seed=seed))
    calib = {"pos_cov_scale": est.pos_cov_scale, "r_var_scale": est.r_var_scale}
    return evaluate(est.model, [t], calib)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--samples", type=int, default=20000)
    ap.add_argument("--epochs", type=int, default=6)
    ap.add_argument("--timing", action="store_true")
    ap.add_argument("--validate", action="store_true")
    args = ap.parse_args()
    if args.validate:
        print("| noise | band (m) | n | median pos err (m) | p90 pos err (m) | median r_tau err (m) | 90% coverage pos / r_tau |")
        print("| --- | --- | --- | --- | --- | --- | --- |")
        for key, m in validation().items():
            noise, band = key.split(" ")
            print(f"| {noise} | {band} | {m['n']} | {m['pos_median_m']:.1f} | {m['pos_p90_m']:.1f} | {m['r_tau_median_m']:.1f} "
                  f"| {m['coverage90_pos']:.2f} / {m['coverage90_r']:.2f} |")
        return
    if args.timing:
        for k, v in timing().items():
            print(f"{k:32s} {v:8.3f} ms (median)")
        return
    print(f"| variant | val NLL | median pos err >100 / 60-100 / 30-60 / <30 m | r_tau err 30-60 m | 90% cov 30-60 | train s |")
    print("| --- | --- | --- | --- | --- | --- |")
    for r in ablation(args.samples, args.epochs):
        print(f"| {r['variant']} | {r['val_loss']:.3f} | {r['>100']:.1f} / {r['60-100']:.1f} / {r['30-60']:.1f} / {r['<30']:.1f} "
              f"| {r['r_tau_30_60']:.1f} | {r['cov_30_60']:.2f} | {r['s']:.0f} |", flush=True)


if __name__ == "__main__":
    main()
