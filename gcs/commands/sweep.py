"""``antijam sweep --n N --seed S``: fly N seeded random scenarios and score them.

Each scenario draws one or two jammers (position near the straight route, danger radius
12-24 m), a start and a target 240-340 m apart in a random direction; it is flown by
``antijam demo`` in its own process (the stub in another), ``--parallel`` at a time.
Success: every vehicle reached its slot and none was jammed. ``mean_path_ratio``: the
mean over vehicles of path length over the straight start-target distance.
``--json``: the last line is ``{"n", "succeeded", "worst_clearance_m", "mean_path_ratio"}``.
"""
from __future__ import annotations

import argparse
import json
import math
import subprocess
import sys
import tempfile
import time
from concurrent.futures import ThreadPoolExecutor
from pathlib import Path
from typing import Any

import numpy as np

from gcs.cli import CliError
from models.scenario import Scenario, parse_scenario

ROOT = Path(__file__).resolve().parents[2]
# Wall seconds one scenario may take before it is counted as failed.
SCENARIO_TIMEOUT_S = 240.0


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--n", type=int, default=10, help="number of scenarios (default 10)")
    parser.add_argument("--seed", type=int, default=1, help="seed of the scenario draws (default 1)")
    parser.add_argument("--speed", type=float, default=10.0, help="stub clock speed (default 10)")
    parser.add_argument("--parallel", type=int, default=2, help="scenarios flown at once (default 2)")
    parser.add_argument("--out", metavar="DIR", help="keep each run's folder here (default: a temporary folder)")
    parser.add_argument("--json", action="store_true", help="end with one JSON line of the totals")


def random_scenario(rng: np.random.Generator, seed: int) -> Scenario:
    """One random scenario: jammers near the route, never over the start or the target."""
    heading = rng.uniform(-math.pi, math.pi)
    dist = rng.uniform(240.0, 340.0)
    start = rng.uniform(-50.0, 50.0, size=2)
    u = np.array([math.cos(heading), math.sin(heading)])
    target = start + dist * u
    n_jam = 2 if rng.random() < 0.3 else 1
    jammers = []
    for k in range(n_jam):
        r_tau = rng.uniform(12.0, 24.0)
        along = rng.uniform(0.35, 0.65) if n_jam == 1 else (0.3 + 0.35 * k + rng.uniform(-0.05, 0.05))
        across = rng.uniform(-20.0, 20.0)
        pos = start + along * dist * u + across * np.array([-u[1], u[0]])
        jammers.append({"x": round(float(pos[0]), 1), "y": round(float(pos[1]), 1), "r_tau_m": round(float(r_tau), 1)})
    doc: dict[str, Any] = {
        "seed": seed,
        "duration_s": 200.0,
        "jammers": jammers,
        "swarm": {"start": {"x": round(float(start[0]), 1), "y": round(float(start[1]), 1)}},
        "target": {"x": round(float(target[0]), 1), "y": round(float(target[1]), 1)},
    }
    return parse_scenario(doc, f"<sweep scenario {seed}>")


def _fly_one(i: int, sc: Scenario, base: Path, speed: float) -> dict[str, Any]:
    d = base / f"run-{i:03d}"
    d.mkdir(parents=True, exist_ok=True)
    f = d / "input.json"
    f.write_text(sc.model_dump_json(), encoding="utf-8")
    cmd = [sys.executable, "-m", "gcs.cli", "demo", "--scenario", str(f), "--out", str(d), "--speed", str(speed), "--quiet"]
    t0 = time.monotonic()
    try:
        r = subprocess.run(cmd, cwd=ROOT, capture_output=True, text=True, timeout=SCENARIO_TIMEOUT_S)
        ok = r.returncode == 0
        err = r.stderr.strip().splitlines()[-1:] if not ok else []
    except subprocess.TimeoutExpired:
        ok, err = False, ["timed out"]
    out: dict[str, Any] = {"i": i, "wall_s": round(time.monotonic() - t0, 1), "error": err[0] if err else None}
    rep = d / "report.json"
    if ok and rep.exists():
        out["report"] = json.loads(rep.read_text(encoding="utf-8"))
    return out


def score(sc: Scenario, res: dict[str, Any]) -> dict[str, Any]:
    """Success, clearance and path ratio of one flown scenario."""
    rep = res.get("report")
    if rep is None:
        return {"ok": False, "clearance": None, "ratio": None, "why": res.get("error") or "no report"}
    n = sc.swarm.vehicles
    straight = math.dist((sc.swarm.start.x, sc.swarm.start.y), (sc.target.x, sc.target.y))
    ratios = [float(v) / straight for v in rep["path_length_m"].values()] if straight > 0 else []
    ok = len(rep["reached"]) == n and not rep["jammed"]
    why = "" if ok else f"reached {len(rep['reached'])}/{n}, jammed {rep['jammed']}"
    return {"ok": ok, "clearance": rep["min_clearance_m"], "ratio": float(np.mean(ratios)) if ratios else None, "why": why}


def run(args: argparse.Namespace) -> int:
    if args.n < 1:
        raise CliError(f"--n: must be at least 1, got {args.n}")
    if not args.speed > 0:
        raise CliError(f"--speed: must be > 0, got {args.speed}")
    if args.parallel < 1:
        raise CliError(f"--parallel: must be at least 1, got {args.parallel}")
    rng = np.random.default_rng(args.seed)
    scenarios = [random_scenario(rng, args.seed * 1000 + i) for i in range(args.n)]
    tmp = None if args.out else tempfile.TemporaryDirectory(prefix="antijam-sweep-")
    base = Path(args.out) if args.out else Path(tmp.name)  # type: ignore[union-attr]
    t0 = time.monotonic()
    scores: list[dict[str, Any]] = [{}] * args.n
    try:
        with ThreadPoolExecutor(max_workers=args.parallel) as pool:
            futures = {pool.submit(_fly_one, i, sc, base, args.speed): i for i, sc in enumerate(scenarios)}
            for k, fut in enumerate(futures):
                i = futures[fut]
                res = fut.result()
                scores[i] = s = score(scenarios[i], res)
                mark = "ok  " if s["ok"] else "FAIL"
                print(f"[{k + 1}/{args.n}] scenario {i}: {mark} clearance {s['clearance']} m, "
                      f"path ratio {s['ratio'] if s['ratio'] is None else round(s['ratio'], 3)}, "
                      f"{res['wall_s']} s {s['why']}", flush=True)
    finally:
        if tmp is not None:
            tmp.cleanup()
    clear = [s["clearance"] for s in scores if s["clearance"] is not None]
    ratios = [s["ratio"] for s in scores if s["ratio"] is not None]
    total = {
        "n": args.n,
        "succeeded": sum(1 for s in scores if s["ok"]),
        "worst_clearance_m": min(clear) if clear else None,
        "mean_path_ratio": round(float(np.mean(ratios)), 4) if ratios else None,
    }
    print(f"succeeded {total['succeeded']}/{args.n}, worst clearance {total['worst_clearance_m']} m, "
          f"mean path ratio {total['mean_path_ratio']}, {time.monotonic() - t0:.0f} s")
    if args.json:
        print(json.dumps(total))
    return 0
