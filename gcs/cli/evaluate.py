"""``antijam eval``: the accuracy table of every estimator against the baselines and the Cramér-Rao bound.

For each noise model (windows of 20 and of 100 packets; 10% log-normal) it draws seeded
snapshots and flights from ``models.lab.dataset``, runs the weighted centroid, least squares
on ln P (multi-start), the snapshot CRB, the GCN (when its weights load), the snapshot
estimator behind ``antijam estimate`` (the GCN's answer as a prior times the likelihood), and the
tracker over whole flights against the track CRB of its window and against least squares
on the same window of the same track (``models.lab.track_baseline``). It prints the table as
Markdown (``--json``: JSON), the out-of-distribution sets as their own table, the inference
times, the issues' checks, and the mismatched-world section (issue 19: the trackers, with and
without the model-free zone, flown past radio-physics jammers and paper ones,
``models.lab.mismatch``). Progress on stderr.
"""
from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path

import numpy as np
from numpy.typing import NDArray

from gcs.cli import CliError
from models.lab import evaluation as ev
from models.lab import mismatch
from models.estimator.baselines import informative, least_squares, weighted_centroid
from models.lab.crb import inside_region, snapshot_bound, track_bound
from models.lab.dataset import OOD_SETS, FlightConfig, sample_flights, sample_snapshots
from models.estimator.likelihood import NoiseModel, r_tau_from_s
from models.estimator.snapshot_estimator import SnapshotEstimator
from models.estimator.tracker import Tracker
from models.lab.track_baseline import TrackLeastSquares

NOISES: tuple[tuple[str, NoiseModel], ...] = (
    ("window 20", NoiseModel("window", 20)),
    ("window 100", NoiseModel("window", 100)),
    ("log-normal 10%", NoiseModel("lognormal", 100, 0.1)),
)
SNAPSHOT_NAME = "GCN posterior (antijam estimate)"
LS_NAME = "LS on ln P, multi-start"
TRACK_LS_NAME = "LS on ln P, track window"


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--quick", action="store_true", help="few cases and flights (seconds, for tests)")
    parser.add_argument("--json", action="store_true", help="print the table and checks as JSON instead of Markdown")
    parser.add_argument("--cases", type=int, default=None, help="snapshots per noise model (default 3000; quick 300)")
    parser.add_argument("--flights", type=int, default=None, help="flights per noise model (default 40; quick 3)")
    parser.add_argument("--seed", type=int, default=1, help="seed of the data (default 1)")
    parser.add_argument("--out", type=Path, default=None, help="also write the output to this file")
    parser.add_argument("--no-gcn", action="store_true", help="leave the GCN out (ML from a grid instead)")
    parser.add_argument("--weights", default=None, help="GCN weights (folder or .pt) instead of the shipped ones")
    parser.add_argument("--mismatch-flights", type=int, default=None,
                        help="flights per world of the mismatched-world section (default 12; quick 2; 0: none)")


def _progress(msg: str) -> None:
    print(f"[eval] {msg}", file=sys.stderr, flush=True)


def _config(noise: NoiseModel, **changes: object) -> FlightConfig:
    return FlightConfig(noise_kind=noise.kind, window_packets=noise.window_packets, lognormal_sigma=noise.lognormal_sigma,
                        **changes)  # type: ignore[arg-type]


def snapshot_results(label: str, noise: NoiseModel, cases: int, seed: int, est: SnapshotEstimator,
                     changes: dict | None = None) -> list[ev.Result]:
    """Every snapshot estimator and the CRB on one noise model's snapshots (``changes``: to the
    data set's ``FlightConfig``, for the out-of-distribution sets)."""
    ss = sample_snapshots(cases, seed, _config(noise, **(changes or {})))
    pos, pm, xy, rt, dist = ss.positions, ss.p, ss.jammer[:, :2], ss.r_tau, ss.distance_m
    inf, args = informative(pm), (ss.p_tau, ss.k)
    out = []
    for name, fn in (("weighted centroid", weighted_centroid), (LS_NAME, least_squares)):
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
    """The tracker over whole flights, least squares on the same window of the same track,
    and the track CRB of that window; tick times (s)."""
    cols: dict[str, list] = {k: [] for k in ("d", "tr", "ls", "truth", "bc", "br")}
    ticks: list[float] = []
    for f in sample_flights(flights, seed, _config(noise)):
        p_tau, k = f.snapshots[0].p_tau, f.snapshots[0].k
        tr = Tracker(p_tau, k, f.snapshots[0].comm_range_m, use_gcn=use_gcn, gcn_weights=weights)
        ls = TrackLeastSquares(noise, p_tau, k, tr.window_s)
        for snap in f.snapshots:
            t0 = time.perf_counter()
            e = tr.update(snap)
            ticks.append(time.perf_counter() - t0)
            j = e.jammers[0] if e.informative and e.jammers else None
            cols["tr"].append(None if j is None else (np.array([j.x, j.y]), j.r_tau_m, j.cov_xy))
            fit_ls = ls.update(snap)
            cols["ls"].append(None if fit_ls is None else (fit_ls[0][:2], float(r_tau_from_s(fit_ls[0][2], p_tau, k)), fit_ls[1][:2, :2]))
        track = np.stack([s.positions for s in f.snapshots])
        times = np.array([s.t for s in f.snapshots])
        cb, rb = track_bound(f.jammer[:2], f.r_tau, track, noise, times, tr.window_s, p_tau, k)
        cols["d"].extend(f.distance_m), cols["bc"].append(cb), cols["br"].extend(rb)
        cols["truth"].extend([(f.jammer[:2], f.r_tau)] * len(f.snapshots))
    d = np.asarray(cols["d"])
    res = [_track_result(label, name, d, cols[key], cols["truth"]) for name, key in (("tracker (flights)", "tr"), (TRACK_LS_NAME, "ls"))]
    inf = res[0].informative
    res[1].informative &= inf  # scored on the ticks the tracker is scored on
    bound = ev.bound_errors(d, np.concatenate(cols["bc"]), np.asarray(cols["br"]), np.random.default_rng(seed), label,
                            informative=inf, name="track Cramér-Rao bound")
    return [res[0], bound, res[1]], ticks


def _track_result(label: str, name: str, d: NDArray, answers: list, truth: list) -> ev.Result:
    """Errors and the 90% region's hits of per-tick answers ((xy, r_tau, cov_xy) or None)."""
    n = len(answers)
    err, r_err, inside, ok = np.zeros(n), np.zeros(n), np.zeros(n, bool), np.zeros(n, bool)
    for i, (a, (xy, rt)) in enumerate(zip(answers, truth)):
        if a is not None:
            e = a[0] - xy
            ok[i], err[i], r_err[i] = True, float(np.linalg.norm(e)), abs(a[1] - rt)
            inside[i] = bool(inside_region(e[None], np.asarray(a[2])[None])[0])
    return ev.Result(label, name, d, err, r_err, ok, inside)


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
    """The issue's must-show checks within 60 m, from the per-case results."""
    out = []
    by = {(r.noise, r.estimator): r for r in results}
    for label, _ in NOISES:
        mine, ls = by.get((label, snapshot_name)), by.get((label, LS_NAME))
        if mine and ls:
            for what, a, b, ok in ev.ratio_check(mine, ls):
                out.append({"check": f"{label}: within 60 m, {what} median <= 0.90x LS", "value": a, "reference": b, "ok": ok})
        tr, tb = by.get((label, "tracker (flights)")), by.get((label, "track Cramér-Rao bound"))
        if tr and tb:
            a, b = ev.near_median(tr), ev.near_median(tb)
            out.append({"check": f"{label}: within 60 m, tracker pos median <= 2x track CRB", "value": a, "reference": b, "ok": bool(a <= 2 * b)})
    return out


def posterior_checks(results: list[ev.Result], ood: list[ev.Result], snapshot_name: str) -> list[dict]:
    """The rest of the must-show: 30-60 m at most 0.75x LS (and within 30 m 0.90x, as within
    60 m), the tracker against least squares
    on the same track, the stated 90% region holding 85-95% in every band (in distribution
    and out of it), and 1.10x LS out of distribution."""
    out = []
    by = {(r.noise, r.estimator): r for r in results + ood}
    for label, _ in NOISES:
        mine, ls = by.get((label, snapshot_name)), by.get((label, LS_NAME))
        if mine and ls:
            for what, a, b, ok in ev.ratio_check(mine, ls, 0.75, 30.0, 60.0):
                out.append({"check": f"{label}: 30-60 m, {what} median <= 0.75x LS", "value": a, "reference": b, "ok": ok})
            for what, a, b, ok in ev.ratio_check(mine, ls, 0.90, 0.0, 30.0):  # "within 60 m" in every band
                out.append({"check": f"{label}: < 30 m, {what} median <= 0.90x LS", "value": a, "reference": b, "ok": ok})
    for res, bands in [(r, ev.BANDS) for r in results] + [(r, ev.OOD_BANDS) for r in ood]:
        if res.estimator == snapshot_name:
            for band, share, ok in ev.calibration_checks(res, bands):
                out.append({"check": f"{res.noise}: {band} m, in 90% region 85-95%", "value": 100 * share, "reference": 90.0, "ok": ok})
    for label, _ in NOISES:
        tr, ls = by.get((label, "tracker (flights)")), by.get((label, TRACK_LS_NAME))
        if tr and ls:
            for what, a, b, ok in ev.ratio_check(tr, ls, 1.0):
                out.append({"check": f"{label}: within 60 m, tracker {what} median <= LS on the same track", "value": a,
                            "reference": b, "ok": ok})
    for res in ood:
        ls = by.get((res.noise, LS_NAME))
        if res.estimator == snapshot_name and ls:
            for what, a, b, ok in ev.ratio_check(res, ls, 1.10, 0.0, np.inf):
                out.append({"check": f"{res.noise}: {what} median <= 1.10x LS", "value": a, "reference": b, "ok": ok})
    return out


def ood_results(cases: int, seed: int, est: SnapshotEstimator) -> list[ev.Result]:
    """The out-of-distribution sets (``models.lab.dataset.OOD_SETS``) under each noise model:
    the GCN, the posterior and least squares (and the rest) on the same snapshots."""
    out = []
    for j, (name, changes) in enumerate(OOD_SETS):
        for i, (label, noise) in enumerate(NOISES):
            _progress(f"out of distribution: {name}, {label}")
            out += snapshot_results(f"{name}, {label}", noise, cases, seed + 200 + 3 * j + i, est, changes)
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
    n_mm = args.mismatch_flights if args.mismatch_flights is not None else (2 if args.quick else 12)
    if n_mm < 0:
        raise CliError(f"--mismatch-flights must be >= 0 (got {n_mm})")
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
    ood = ood_results(max(cases // 3, 10), args.seed, est)
    mm = mismatch.run(n_mm, args.seed + 300, progress=_progress) if n_mm else []
    _progress("timing")
    times = timings(est, args.seed, 40 if args.quick else 200)
    times["tracker_tick_ms_median"] = 1e3 * float(np.median(ticks))
    times["tracker_tick_ms_p90"] = 1e3 * float(np.percentile(ticks, 90))
    table = ev.rows(results)
    snap_name = SNAPSHOT_NAME if est.has_gcn else "ML, multi-start (antijam estimate, no GCN)"
    found = checks(results, snap_name)
    ood_table = ev.rows(ood, ev.OOD_BANDS)
    more = posterior_checks(results, ood, snap_name)
    if args.json:
        text = json.dumps({"rows": ev.to_json(table), "ood_rows": ev.to_json(ood_table), "timing_ms": times,
                           "checks": found, "posterior_checks": more, "mismatched_worlds": mismatch.as_json(mm)}, indent=1)
    else:
        text = _markdown(table, ood_table, times, found + more)
        if mm:
            text += "\n\nMismatched worlds (flights, link loss of 20-packet windows, no JAM_P; models/lab/mismatch.py):\n\n"
            text += mismatch.markdown(mm)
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


def _markdown(table: list[ev.Row], ood_table: list[ev.Row], times: dict[str, float], found: list[dict]) -> str:
    lines = [ev.markdown(table), "", "Out of distribution (never in training):", "", ev.markdown(ood_table)]
    lines += ["", "| inference | ms |", "|---|---|"]
    lines += [f"| {k} | {v:.2f} |" for k, v in times.items()]
    lines += ["", "| check | value | reference | holds |", "|---|---|---|---|"]
    lines += [f"| {c['check']} | {c['value']:.2f} | {c['reference']:.2f} | {'yes' if c['ok'] else 'NO'} |" for c in found]
    return "\n".join(lines)
