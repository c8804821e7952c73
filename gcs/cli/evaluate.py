"""``antijam eval``: the accuracy table of every estimator against the baselines and the Cramér-Rao bound.

For each noise model (windows of 20 and of 100 packets; 10% log-normal) it draws seeded
snapshots and flights from ``models.lab.dataset``, runs the weighted centroid, least squares
on ln P (multi-start), the snapshot CRB, the GCN (when its weights load), the snapshot
estimator behind ``antijam estimate`` (GCN refined by maximum likelihood), and the
tracker over whole flights against the track CRB of its window. It prints the table as
Markdown (``--json``: JSON), the inference times, and the issue's checks. Progress on stderr.
"""
from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path

import numpy as np

from gcs.cli import CliError
from models.lab import evaluation as ev
from models.estimator.baselines import informative, least_squares, weighted_centroid
from models.lab.crb import inside_region, snapshot_bound, track_bound
from models.lab.dataset import FlightConfig, sample_flights, sample_snapshots
from models.estimator.likelihood import NoiseModel
from models.estimator.snapshot_estimator import SnapshotEstimator
from models.estimator.tracker import Tracker

NOISES: tuple[tuple[str, NoiseModel], ...] = (
    ("window 20", NoiseModel("window", 20)),
    ("window 100", NoiseModel("window", 100)),
    ("log-normal 10%", NoiseModel("lognormal", 100, 0.1)),
)
SNAPSHOT_NAME = "GCN + ML (antijam estimate)"


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--quick", action="store_true", help="few cases and flights (seconds, for tests)")
    parser.add_argument("--json", action="store_true", help="print the table and checks as JSON instead of Markdown")
    parser.add_argument("--cases", type=int, default=None, help="snapshots per noise model (default 3000; quick 300)")
    parser.add_argument("--flights", type=int, default=None, help="flights per noise model (default 40; quick 3)")
    parser.add_argument("--seed", type=int, default=1, help="seed of the data (default 1)")
    parser.add_argument("--out", type=Path, default=None, help="also write the output to this file")
    parser.add_argument("--no-gcn", action="store_true", help="leave the GCN out (ML from a grid instead)")
    parser.add_argument("--weights", default=None, help="GCN weights (folder or .pt) instead of the shipped ones")


def _progress(msg: str) -> None:
    print(f"[eval] {msg}", file=sys.stderr, flush=True)


def _config(noise: NoiseModel) -> FlightConfig:
    return FlightConfig(noise_kind=noise.kind, window_packets=noise.window_packets, lognormal_sigma=noise.lognormal_sigma)


def snapshot_results(label: str, noise: NoiseModel, cases: int, seed: int, est: SnapshotEstimator) -> list[ev.Result]:
    """Every snapshot estimator and the CRB on one noise model's snapshots."""
    ss = sample_snapshots(cases, seed, _config(noise))
    pos, pm, xy, rt, dist = ss.positions, ss.p, ss.jammer[:, :2], ss.r_tau, ss.distance_m
    inf, args = informative(pm), (ss.p_tau, ss.k)
    out = []
    for name, fn in (("weighted centroid", weighted_centroid), ("LS on ln P, multi-start", least_squares)):
        theta, cov = fn(pos, pm, noise, *args)
        out.append(ev.theta_result(label, name, dist, theta, cov, xy, rt, inf, *args))
    cov_b, r_std = snapshot_bound(xy, rt, pos, noise, *args)
    out.append(ev.bound_errors(dist, cov_b, r_std, np.random.default_rng(seed), label, informative=inf))
    gcn = getattr(est, "_gcn", None)
    if gcn is not None:
        g = gcn.estimate_arrays(pos, ss.velocities, pm, ss.dpdt, ss.window_packets, ss.comm_range_m, *args)
        err = g.xy - xy
        out.append(ev.Result(label, "GCN", dist, np.linalg.norm(err, axis=1), np.abs(g.r_tau_m - rt), inf, inside_region(err, g.cov_xy)))
    theta, cov = est.estimate_arrays(pos, ss.velocities, pm, ss.dpdt, noise, *args, comm_range_m=ss.comm_range_m)
    name = SNAPSHOT_NAME if est.has_gcn else "ML, multi-start (antijam estimate, no GCN)"
    out.append(ev.theta_result(label, name, dist, theta, cov, xy, rt, inf, *args))
    return out


def tracker_results(label: str, noise: NoiseModel, flights: int, seed: int, use_gcn: bool, weights: str | None = None) -> tuple[list[ev.Result], list[float]]:
    """The tracker over whole flights, and the track CRB of its window; tick times (s)."""
    cols: dict[str, list] = {k: [] for k in ("d", "e", "r", "inf", "in", "bd", "bc", "br")}
    ticks: list[float] = []
    for f in sample_flights(flights, seed, _config(noise)):
        tr = Tracker(f.snapshots[0].p_tau, f.snapshots[0].k, f.snapshots[0].comm_range_m, use_gcn=use_gcn, gcn_weights=weights)
        for snap, d in zip(f.snapshots, f.distance_m):
            t0 = time.perf_counter()
            e = tr.update(snap)
            ticks.append(time.perf_counter() - t0)
            ok = e.informative and bool(e.jammers)
            j = e.jammers[0] if ok else None
            err = np.array([j.x, j.y]) - f.jammer[:2] if j else np.zeros(2)
            cols["d"].append(d), cols["inf"].append(ok), cols["e"].append(float(np.linalg.norm(err)))
            cols["r"].append(abs(j.r_tau_m - f.r_tau) if j else 0.0)
            cols["in"].append(bool(inside_region(err[None], j.cov_xy[None])[0]) if j else False)
        track = np.stack([s.positions for s in f.snapshots])
        times = np.array([s.t for s in f.snapshots])
        cb, rb = track_bound(f.jammer[:2], f.r_tau, track, noise, times, tr.window_s, f.snapshots[0].p_tau, f.snapshots[0].k)
        cols["bd"].extend(f.distance_m), cols["bc"].append(cb), cols["br"].extend(rb)
    a = {k: np.asarray(v) for k, v in cols.items() if k != "bc"}
    res = ev.Result(label, "tracker (flights)", a["d"], a["e"], a["r"], a["inf"].astype(bool), a["in"].astype(bool))
    bound = ev.bound_errors(a["bd"], np.concatenate(cols["bc"]), a["br"], np.random.default_rng(seed), label,
                            informative=a["inf"].astype(bool), name="track Cramér-Rao bound")
    return [res, bound], ticks


def timings(est: SnapshotEstimator, seed: int, singles: int = 200, batches: int = 3) -> dict[str, float]:
    """Inference times (ms): one six-vehicle snapshot through ``estimate`` (the ``antijam
    estimate`` path; median and min over ``singles`` snapshots, wall clock and CPU), and a
    batch of 1,000 through ``estimate_arrays`` (best of ``batches`` runs, wall and CPU).

    Best-of and CPU time are what the code costs; on a machine shared with other jobs the
    wall-clock median also carries the scheduler's delays."""
    ss = sample_snapshots(1000, seed + 7, _config(NoiseModel("window", 100)))
    snaps = [ss.snapshot(i) for i in range(singles)]
    for s in snaps[:20]:  # warm-up: first calls fill caches and allocators
        est.estimate(s)
    wall, cpu = [], []
    for s in snaps:
        t0, c0 = time.perf_counter(), time.process_time()
        est.estimate(s)
        cpu.append(time.process_time() - c0)
        wall.append(time.perf_counter() - t0)
    noise = NoiseModel("window", 100)
    est.estimate_arrays(ss.positions, ss.velocities, ss.p, ss.dpdt, noise)
    b_wall, b_cpu = [], []
    for _ in range(batches):
        t0, c0 = time.perf_counter(), time.process_time()
        est.estimate_arrays(ss.positions, ss.velocities, ss.p, ss.dpdt, noise)
        b_cpu.append(time.process_time() - c0)
        b_wall.append(time.perf_counter() - t0)
    return {
        "snapshot_ms_median": 1e3 * float(np.median(wall)), "snapshot_ms_min": 1e3 * min(wall),
        "snapshot_cpu_ms_median": 1e3 * float(np.median(cpu)),
        "batch1000_ms": 1e3 * min(b_wall), "batch1000_cpu_ms": 1e3 * min(b_cpu),
    }


def checks(results: list[ev.Result], snapshot_name: str) -> list[dict]:
    """The issue's must-show checks, from the per-case results."""
    out = []
    by = {(r.noise, r.estimator): r for r in results}
    for label, _ in NOISES:
        mine, ls = by.get((label, snapshot_name)), by.get((label, "LS on ln P, multi-start"))
        if mine and ls:
            for what, a, b, ok in ev.ratio_check(mine, ls):
                out.append({"check": f"{label}: within 60 m, {what} median <= 1.10x LS", "value": a, "reference": b, "ok": ok})
        tr, tb = by.get((label, "tracker (flights)")), by.get((label, "track Cramér-Rao bound"))
        if tr and tb:
            a, b = ev.near_median(tr), ev.near_median(tb)
            out.append({"check": f"{label}: within 60 m, tracker pos median <= 2x track CRB", "value": a, "reference": b, "ok": bool(a <= 2 * b)})
    return out


def _one_thread() -> None:
    """Small graphs: torch's thread pool only adds contention (2-core machines above all)."""
    try:
        import torch

        torch.set_num_threads(1)
    except ImportError:
        pass


def run(args: argparse.Namespace) -> int:
    _check_out(args.out)  # before minutes of work, not after
    cases = args.cases or (300 if args.quick else 3000)
    flights = args.flights or (3 if args.quick else 40)
    if cases < 10 or flights < 1:
        raise CliError(f"--cases must be >= 10 and --flights >= 1 (got {cases}, {flights})")
    _one_thread()
    est = SnapshotEstimator(use_gcn=not args.no_gcn, weights=args.weights)
    if args.weights and not est.has_gcn:
        raise CliError(f"--weights {args.weights}: the GCN weights do not load")
    _progress(f"{cases} snapshots and {flights} flights per noise model; GCN {'on' if est.has_gcn else 'off'}")
    results: list[ev.Result] = []
    ticks: list[float] = []
    for i, (label, noise) in enumerate(NOISES):
        _progress(f"{label}: snapshots")
        results += snapshot_results(label, noise, cases, args.seed + i, est)
        _progress(f"{label}: tracker over {flights} flights")
        res, t = tracker_results(label, noise, flights, args.seed + 100 + i, est.has_gcn, args.weights)
        results += res
        ticks += t
    _progress("timing")
    times = timings(est, args.seed, 40 if args.quick else 200)
    times["tracker_tick_ms_median"] = 1e3 * float(np.median(ticks))
    times["tracker_tick_ms_p90"] = 1e3 * float(np.percentile(ticks, 90))
    table = ev.rows(results)
    snap_name = SNAPSHOT_NAME if est.has_gcn else "ML, multi-start (antijam estimate, no GCN)"
    found = checks(results, snap_name)
    text = json.dumps({"rows": ev.to_json(table), "timing_ms": times, "checks": found}, indent=1) if args.json else _markdown(table, times, found)
    print(text)
    if args.out:
        args.out.write_text(text + "\n", encoding="utf-8")
    return 0


def _check_out(out: Path | None) -> None:
    """``--out`` must be a file that can be written: its folder there, itself not a folder."""
    if out is None:
        return
    if out.is_dir():
        raise CliError(f"--out: {out} is a folder, not a file")
    if not out.parent.is_dir():
        raise CliError(f"--out: folder {out.parent} does not exist")


def _markdown(table: list[ev.Row], times: dict[str, float], found: list[dict]) -> str:
    lines = [ev.markdown(table), "", "| inference | ms |", "|---|---|"]
    lines += [f"| {k} | {v:.2f} |" for k, v in times.items()]
    lines += ["", "| check | value | reference | holds |", "|---|---|---|---|"]
    lines += [f"| {c['check']} | {c['value']:.2f} | {c['reference']:.2f} | {'yes' if c['ok'] else 'NO'} |" for c in found]
    return "\n".join(lines)
