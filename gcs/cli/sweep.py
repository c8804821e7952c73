"""``antijam sweep --n N --seed S``: fly N seeded random scenarios and score them.

Scenario ``i`` of seed ``S`` is drawn from its own generator ``default_rng([S, i])``, so
a sweep is reproducible and ``--n 4`` flies the first four scenarios of ``--n 50``.

The distribution (``random_scenario``), local metres:

- start: the formation centre uniform in a 100 m square around home; the target 240-340 m
  away in a uniform random direction; the paper's swarm (six vehicles, triangle, 10 m
  spacing, 5 m/s) and world (``P_tau`` 0.5, k 1, comm range 20 m);
- one jammer (70 %) or two (30 %), each with danger radius ``r_tau`` uniform in 8-40 m;
- one jammer sits 35-65 % of the way along the straight route, two at 25-40 % and 60-75 %;
  each is offset across the route uniformly within ``+-(r_tau + 10 m)``, so the danger
  disc always meets the 20 m-wide swarm's straight corridor: avoidance matters in
  every scenario (the vehicles on the far side may pass straight);
- rejected and drawn again until: start and target are at least ``max(2.5 r_tau,
  r_tau + 40 m)`` from every jammer (the vehicles start and end where P <= 0.18, well
  outside every danger zone), and two jammers' danger discs are at least 60 m apart
  edge to edge (a gap the swarm can use, where the combined P stays below ``P_tau``);
  the target is then always reachable round either side.

Flights run in ``--parallel`` worker processes (each loads the estimator once), each
flight the stub as its own process and the GCS over real UDP (``gcs.app.run.fly``). By
default one flight per two cores: a flight is two busy processes, and at ``--speed 10`` a
GCS starved of CPU flies ten times its delay (on 2 cores, two flights at once took 2.6 s
of vehicle time, median, from a tick's input to its missions, 9 s at worst, and vehicles
flew into discs meanwhile).
Success: every vehicle reached its slot and none was jammed. Paths are measured against
the known-jammer optimum (``gcs.control.optimum``, each report's ``path_optimum_m``):
``path_ratio`` is flown over optimum pooled over every vehicle of every flight,
``path_ratio_worst`` the worst single vehicle's, ``time_ratio`` the mission times over the
optimum's times (pooled), ``worst_clearance_m`` the smallest distance any vehicle kept to a
true danger-disc edge, ``worst_separation_m`` the closest two vehicles of one flight came (each
report's ``min_separation_m``). ``--json``: the last line is ``{"n", "succeeded", "jammed",
"worst_clearance_m", "worst_separation_m", "path_ratio", "path_ratio_worst", "time_ratio"}``.
``--world sinr``, ``--no-jam-p`` and ``--cruise-mps X`` fly the same geometry in other worlds:
jammers that follow the SINR law, vehicles that send no JAM_P, a cruise speed of the
vehicles' own (``gcs.cli.sweep_worlds`` documents the ranges drawn).
Each run's folder (report, tlog, truth) is kept under ``--out`` (default: a fresh
``runs/sweep-<timestamp>/``). Exit status 1 when any scenario failed, as ``antijam demo``; SIGTERM or SIGINT
ends the flight in progress at its next tick (its stub stopped), prints the totals of those flown and
exits 130.
"""
from __future__ import annotations

import argparse
import json
import math
import multiprocessing
import os
import threading
import time
from collections.abc import Iterator
from concurrent.futures import ProcessPoolExecutor, as_completed
from pathlib import Path
from typing import Any

import numpy as np

from gcs.cli import CliError, stop_on_signals
from gcs.cli.sweep_worlds import R_TAU_M, WORLDS, as_sinr, describe, radius_range, with_radio_and_cruise, zone_text
from models.world.scenario import Scenario, parse_scenario

# Scenarios that fly too long count as failed through the run's own wall-clock guard.
ROUTE_M = (240.0, 340.0)
TWO_JAMMERS_SHARE = 0.3
GAP_BETWEEN_ZONES_M = 60.0
DRAW_TRIES = 1000


def default_parallel() -> int:
    """Flights at once by default: one per two cores this process may use (module doc)."""
    try:
        cores = len(os.sched_getaffinity(0))
    except (AttributeError, OSError):
        cores = os.cpu_count() or 2
    return max(1, cores // 2)


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parallel = default_parallel()
    parser.add_argument("--n", type=int, default=10, help="number of scenarios (default 10)")
    parser.add_argument("--seed", type=int, default=1, help="seed of the scenario draws (default 1)")
    parser.add_argument("--speed", type=float, default=10.0, help="stub clock speed (default 10)")
    parser.add_argument("--parallel", type=int, default=parallel,
                        help=f"scenarios flown at once (default: one per two cores, {parallel} here)")
    parser.add_argument("--out", metavar="DIR", help="keep each run's folder here (default: a fresh runs/sweep-<timestamp>/)")
    parser.add_argument("--json", action="store_true", help="end with one JSON line of the totals")
    parser.add_argument("--autopilot", choices=("ardupilot", "px4", "mixed"), default="ardupilot",
                        help="the stub's vehicles behave as ArduCopter, PX4, or alternate (default ardupilot)")
    parser.add_argument("--margin", type=float, default=None,
                        help="the GCS's safety trade (config `margin`, default 1: docs/PATHS.md)")
    parser.add_argument("--world", choices=WORLDS, default="paper",
                        help="the jammers' law: paper (P = A**r) or sinr (loss vs SINR, shadowing; gcs/cli/sweep_worlds.py)")
    parser.add_argument("--no-jam-p", action="store_true",
                        help="vehicles send no JAM_P/JAM_N, only what ArduPilot/PX4 send (radio.report_jam_p = false)")
    parser.add_argument("--cruise-mps", type=float, default=None, metavar="X",
                        help="the vehicles' own default cruise, m/s (WPNAV_SPEED; default: the scenario's 5)")


def scenario_for(seed: int, i: int, world: str = "paper", jam_p: bool = True, cruise_mps: float | None = None) -> Scenario:
    """Scenario ``i`` of a sweep seeded ``seed`` (independent of how many are flown), in ``world``
    with JAM_P on or off and the vehicles' cruise (``gcs.cli.sweep_worlds``)."""
    return random_scenario(np.random.default_rng([seed, i]), seed * 1000 + i, world, jam_p, cruise_mps)


def with_autopilot(sc: Scenario, autopilot: str) -> Scenario:
    """``sc`` flown by ArduCopter, PX4 or (``mixed``) both, alternating by sysid."""
    kinds = ["ardupilot", "px4"]
    ap: Any = [kinds[i % 2] for i in range(sc.swarm.vehicles)] if autopilot == "mixed" else autopilot
    return sc.model_copy(update={"swarm": sc.swarm.model_copy(update={"autopilot": ap})})


def random_scenario(rng: np.random.Generator, seed: int, world: str = "paper", jam_p: bool = True,
                    cruise_mps: float | None = None) -> Scenario:
    """One random scenario from the distribution in the module docstring (``sweep_worlds``: the others)."""
    for _ in range(DRAW_TRIES):
        doc = _draw(rng, seed, radius_range(world))
        if doc is not None and world == "sinr":
            doc = as_sinr(doc, rng)
        if doc is not None:
            return parse_scenario(with_radio_and_cruise(doc, jam_p, cruise_mps), f"<sweep scenario {seed}>")
    raise RuntimeError("no scenario met the constraints")  # pragma: no cover - needs ~0 luck


def _draw(rng: np.random.Generator, seed: int, r_range: tuple[float, float] = R_TAU_M) -> dict[str, Any] | None:
    heading = rng.uniform(-math.pi, math.pi)
    dist = rng.uniform(*ROUTE_M)
    start = rng.uniform(-50.0, 50.0, size=2)
    u = np.array([math.cos(heading), math.sin(heading)])
    n_left = np.array([-u[1], u[0]])
    target = start + dist * u
    n_jam = 2 if rng.random() < TWO_JAMMERS_SHARE else 1
    spans = [(0.35, 0.65)] if n_jam == 1 else [(0.25, 0.40), (0.60, 0.75)]
    jams: list[tuple[np.ndarray, float]] = []
    for lo, hi in spans:
        r_tau = rng.uniform(*r_range)
        pos = start + rng.uniform(lo, hi) * dist * u + rng.uniform(-1.0, 1.0) * (r_tau + 10.0) * n_left
        jams.append((pos, r_tau))
    for pos, r in jams:
        keep_off = max(2.5 * r, r + 40.0)
        if np.linalg.norm(pos - start) < keep_off or np.linalg.norm(pos - target) < keep_off:
            return None
    if n_jam == 2 and np.linalg.norm(jams[0][0] - jams[1][0]) - jams[0][1] - jams[1][1] < GAP_BETWEEN_ZONES_M:
        return None
    return {
        "seed": seed,
        "duration_s": 200.0,
        "jammers": [{"x": round(float(p[0]), 1), "y": round(float(p[1]), 1), "r_tau_m": round(float(r), 1)} for p, r in jams],
        "swarm": {"start": {"x": round(float(start[0]), 1), "y": round(float(start[1]), 1)}},
        "target": {"x": round(float(target[0]), 1), "y": round(float(target[1]), 1)},
    }


# ---- flying, in worker processes ------------------------------------------------------
_ESTIMATORS: dict[tuple[float, ...], Any] = {}


def _estimator_for(sc: Scenario) -> Any:
    """One tracker per world per worker process (torch and the GCN load once), reset per flight."""
    from gcs.app.config import config_for_scenario
    from gcs.app.assembly import make_estimator

    key = (sc.world.p_tau, sc.world.k, sc.world.comm_range_m)
    if key not in _ESTIMATORS:
        _ESTIMATORS[key] = make_estimator(config_for_scenario(sc, 14540))
    est = _ESTIMATORS[key]
    est.reset()
    return est


def _fly_one(i: int, doc: str, base: str, speed: float, margin: float | None = None,
             stop: threading.Event | None = None) -> dict[str, Any]:
    """Fly one scenario (JSON text) in this worker; the report, or the reason there is none.
    ``stop`` (one flight at a time, in the sweep's own process): set by SIGTERM/SIGINT, it ends the
    flight at its next tick, its stub stopped."""
    from gcs.app.run import RunError, fly

    sc = Scenario.model_validate_json(doc)
    d = Path(base) / f"run-{i:03d}"
    est = _estimator_for(sc)  # before the stub starts: loading torch and the GCN (seconds) would eat its clock
    t0 = time.monotonic()
    out: dict[str, Any] = {"i": i, "error": None}
    try:
        res = fly(sc, d, speed, estimator=est, config=None if margin is None else {"margin": margin}, stop=stop)
        out["report"] = res.report
        out["interrupted"] = res.interrupted
    except (RunError, OSError) as e:
        out["error"] = f"{type(e).__name__}: {e}"
    out["wall_s"] = round(time.monotonic() - t0, 1)
    return out


def _flights(scenarios: list[Scenario], base: Path, speed: float, workers: int,
             margin: float | None = None, stop: threading.Event | None = None) -> Iterator[dict[str, Any]]:
    """Each scenario's ``_fly_one`` result as it ends: in ``workers`` spawned processes, or
    one after another in this process for one worker (no second interpreter to start). Once ``stop``
    is set no flight begins: the one in this process ends at its next tick; the workers' running
    flights end as they do (each stops its own stub), the rest are cancelled."""
    stop = stop or threading.Event()
    if workers == 1:
        for i, sc in enumerate(scenarios):
            if stop.is_set():
                return
            yield _fly_one(i, sc.model_dump_json(), str(base), speed, margin, stop)
        return
    ctx = multiprocessing.get_context("spawn")
    with ProcessPoolExecutor(max_workers=workers, mp_context=ctx) as pool:
        futs = [pool.submit(_fly_one, i, sc.model_dump_json(), str(base), speed, margin) for i, sc in enumerate(scenarios)]
        for fut in as_completed(futs):
            if stop.is_set():
                for f in futs:
                    f.cancel()
            if not fut.cancelled():
                yield fut.result()


def score(sc: Scenario, res: dict[str, Any]) -> dict[str, Any]:
    """Success, clearance and path ratio (against the known-jammer optimum) of one flown scenario."""
    rep = res.get("report")
    if rep is None:
        return {"ok": False, "clearance": None, "ratio": None, "worst": None, "jammed": 0, "flown_m": 0.0,
                "optimum_m": 0.0, "time_s": 0.0, "optimum_s": 0.0, "why": res.get("error") or "no report"}
    n = sc.swarm.vehicles
    opt = {k: v for k, v in rep["path_optimum_m"].items() if v is not None}
    ok = len(rep["reached"]) == n and not rep["jammed"]
    why = "" if ok else f"reached {len(rep['reached'])}/{n}, jammed {rep['jammed']}"
    return {"ok": ok, "clearance": rep["min_clearance_m"], "separation": rep.get("min_separation_m"),
            "ratio": rep["path_ratio"], "worst": rep["path_ratio_worst"],
            "jammed": len(rep["jammed"]), "flown_m": sum(float(rep["path_length_m"][k]) for k in opt),
            "optimum_m": sum(float(v) for v in opt.values()), "time_s": float(rep["mission_time_s"]),
            "optimum_s": float(rep["optimum_time_s"] or 0.0), "why": why,
            "reaction": rep.get("reaction_s", {}).get("median"), "reaction_max": rep.get("reaction_s", {}).get("max")}


def totals(n: int, scores: list[dict[str, Any]]) -> dict[str, Any]:
    """The sweep's totals (module doc): pooled ratios, the worst vehicle, the worst clearance."""
    clear = [s["clearance"] for s in scores if s.get("clearance") is not None]
    apart = [s["separation"] for s in scores if s.get("separation") is not None]
    worst = [s["worst"] for s in scores if s.get("worst") is not None]
    flown, opt = sum(s.get("flown_m", 0.0) for s in scores), sum(s.get("optimum_m", 0.0) for s in scores)
    t, t_opt = sum(s.get("time_s", 0.0) for s in scores if s.get("optimum_s")), sum(s.get("optimum_s", 0.0) for s in scores)
    return {
        "n": n,
        "succeeded": sum(1 for s in scores if s.get("ok")),
        "jammed": sum(s.get("jammed", 0) for s in scores),
        "worst_clearance_m": min(clear) if clear else None,
        "worst_separation_m": min(apart) if apart else None,
        "path_ratio": round(flown / opt, 4) if opt > 0 else None,
        "path_ratio_worst": round(max(worst), 4) if worst else None,
        "time_ratio": round(t / t_opt, 4) if t_opt > 0 else None,
        # tick to ACCEPTED (wall s): the median of the flights' medians, and the worst
        "reaction_s": {"median": _median([s["reaction"] for s in scores if s.get("reaction") is not None]),
                       "max": max((s["reaction_max"] for s in scores if s.get("reaction_max") is not None), default=None)},
    }


def _median(xs: list[float]) -> float | None:
    return round(float(np.median(xs)), 3) if xs else None


def _check(args: argparse.Namespace) -> None:
    if args.n < 1:
        raise CliError(f"--n: must be at least 1, got {args.n}")
    if not args.speed > 0:
        raise CliError(f"--speed: must be > 0, got {args.speed}")
    if args.margin is not None and not 0.25 <= args.margin <= 4.0:
        raise CliError(f"--margin: must be within 0.25..4, got {args.margin}")
    if args.parallel < 1:
        raise CliError(f"--parallel: must be at least 1, got {args.parallel}")
    if args.cruise_mps is not None and not 0 < args.cruise_mps <= 50:
        raise CliError(f"--cruise-mps: must be in (0, 50] m/s, got {args.cruise_mps}")


def _line(k: int, n: int, sc: Scenario, s: dict[str, Any], wall_s: float) -> str:
    jams = zone_text(sc)
    time_ratio = round(s["time_s"] / s["optimum_s"], 3) if s["optimum_s"] else None
    return (f"[{k}/{n}] scenario {sc.seed}: {'ok  ' if s['ok'] else 'FAIL'} clearance {s['clearance']} m, "
            f"separation {s.get('separation')} m, "
            f"path ratio {s['ratio']} (worst vehicle {s['worst']}), time ratio {time_ratio}, {wall_s} s ({jams}) {s['why']}")


def run(args: argparse.Namespace) -> int:
    _check(args)
    jam_p = not args.no_jam_p
    scenarios = [with_autopilot(scenario_for(args.seed, i, args.world, jam_p, args.cruise_mps), args.autopilot)
                 for i in range(args.n)]
    base = _out_base(args.out)
    print(f"runs kept in {base}; {describe(args.world, jam_p, args.cruise_mps)}", flush=True)
    t0 = time.monotonic()
    stop = stop_on_signals()  # SIGTERM used to kill the sweep and leave its flight's stub flying on its own
    scores: list[dict[str, Any]] = [{} for _ in range(args.n)]
    flown: list[int] = []
    for k, res in enumerate(_flights(scenarios, base, args.speed, min(args.parallel, args.n), args.margin, stop), start=1):
        i = res["i"]
        if res.get("interrupted"):
            print(f"[{k}/{args.n}] scenario {scenarios[i].seed}: interrupted, not scored (its run folder holds what was known)",
                  flush=True)
            continue
        scores[i] = s = score(scenarios[i], res)
        flown.append(i)
        print(_line(k, args.n, scenarios[i], s, res["wall_s"]), flush=True)
    if stop.is_set():
        print(f"antijam sweep: interrupted after {len(flown)} of {args.n} flights; totals over those", flush=True)
        total = totals(len(flown), [scores[i] for i in flown])
        _print_totals(total, len(flown), t0, args.json)
        return 130
    total = totals(args.n, scores)
    _print_totals(total, args.n, t0, args.json)
    return 0 if total["succeeded"] == args.n else 1


def _print_totals(total: dict[str, Any], n: int, t0: float, as_json: bool) -> None:
    share = f"{100.0 * total['succeeded'] / n:.0f} %" if n else "-"
    print(f"succeeded {total['succeeded']}/{n} ({share}), "
          f"jammed {total['jammed']}, worst clearance {total['worst_clearance_m']} m, "
          f"closest two vehicles {total['worst_separation_m']} m, path ratio to the "
          f"known-jammer optimum {total['path_ratio']} (worst vehicle {total['path_ratio_worst']}), "
          f"time ratio {total['time_ratio']}, reaction median {total['reaction_s']['median']} s "
          f"(max {total['reaction_s']['max']} s), {time.monotonic() - t0:.0f} s wall", flush=True)
    if as_json:
        print(json.dumps(total))


def _out_base(arg: str | None) -> Path:
    """The folder the runs are kept in, made now (a file there, or one that cannot be made, is one line)."""
    base = Path(arg) if arg else Path("runs") / time.strftime("sweep-%Y%m%d-%H%M%S")
    if base.exists() and not base.is_dir():
        raise CliError(f"--out: {base} is a file, not a folder")
    try:
        base.mkdir(parents=True, exist_ok=True)
    except OSError as e:
        raise CliError(f"--out: cannot make {base}: {e.strerror}") from None
    return base
