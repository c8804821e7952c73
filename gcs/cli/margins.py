"""``antijam margins --n N --seed S --margins 0.5,1,2 --plot FILE``: what safety costs.

For each value of the GCS's ``margin`` setting (docs/PATHS.md: it scales the fixed margin
beyond the estimated danger radius, the uncertainty multiple and the plan pad together)
the same ``N`` seeded sweep scenarios are flown (``gcs.cli.sweep``: the stub as its own
process, the GCS over real UDP) and scored against the known-jammer optimum. One line per
margin: flights that succeeded, vehicles jammed, the worst clearance kept to a true danger
disc, the pooled path ratio and the worst vehicle's. ``--plot``: path ratio against minimum
clearance, one point per flight and one marker per margin (the pooled ratio at the worst
clearance). ``--closed-loop``: the same scenarios flown in this process against a kinematic
swarm (``gcs.cli.closedloop``), for comparing settings without the machine's load in the
numbers; not the product's flight. ``--json``: the last line is ``{"margins": [{"margin", ...totals}]}``.
Exit status 1 when any flight failed, as ``antijam sweep``.
"""
from __future__ import annotations

import argparse
import json
import time
from pathlib import Path
from typing import Any

from gcs.cli import CliError
from gcs.cli import sweep


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--n", type=int, default=10, help="scenarios per margin (default 10)")
    parser.add_argument("--seed", type=int, default=1, help="seed of the scenario draws (default 1)")
    parser.add_argument("--margins", default="0.5,1,2", help="comma-separated margin values (default 0.5,1,2)")
    parser.add_argument("--speed", type=float, default=10.0, help="stub clock speed (default 10)")
    parallel = sweep.default_parallel()
    parser.add_argument("--parallel", type=int, default=parallel,
                        help=f"scenarios flown at once (default: one per two cores, {parallel} here)")
    parser.add_argument("--out", metavar="DIR", help="keep each run's folder here (default: a fresh runs/margins-<timestamp>/)")
    parser.add_argument("--plot", metavar="FILE", help="write the path ratio against clearance figure here (.png)")
    parser.add_argument("--json", action="store_true", help="end with one JSON line of the totals")
    parser.add_argument("--closed-loop", action="store_true",
                        help="fly each scenario in this process against a kinematic swarm (gcs.cli.closedloop), not the stub")


def parse_margins(text: str) -> list[float]:
    """The margin values of ``--margins`` (each within the config's 0.25..4), or a CliError."""
    try:
        values = [float(v) for v in text.split(",") if v.strip()]
    except ValueError:
        raise CliError(f"--margins: expected comma-separated numbers, got {text!r}") from None
    if not values:
        raise CliError("--margins: no value given")
    bad = [v for v in values if not 0.25 <= v <= 4.0]
    if bad:
        raise CliError(f"--margins: each must be within 0.25..4, got {bad[0]}")
    return values


def run(args: argparse.Namespace) -> int:
    margins = parse_margins(args.margins)
    if args.n < 1:
        raise CliError(f"--n: must be at least 1, got {args.n}")
    if not args.speed > 0:
        raise CliError(f"--speed: must be > 0, got {args.speed}")
    if args.parallel < 1:
        raise CliError(f"--parallel: must be at least 1, got {args.parallel}")
    if args.plot and Path(args.plot).suffix.lower() != ".png":
        raise CliError(f"--plot: expected a .png file, got {args.plot}")
    base = Path(args.out) if args.out else Path("runs") / time.strftime("margins-%Y%m%d-%H%M%S")
    scenarios = [sweep.scenario_for(args.seed, i) for i in range(args.n)]
    results: list[dict[str, Any]] = []
    for m in margins:
        scores: list[dict[str, Any]] = [{} for _ in scenarios]
        if args.closed_loop:
            for i, s in _closed_loop(scenarios, m, min(args.parallel, args.n)):
                scores[i] = s
        else:
            folder = sweep._out_base(str(base / f"margin-{m:g}"))
            for res in sweep._flights(scenarios, folder, args.speed, min(args.parallel, args.n), m):
                scores[res["i"]] = sweep.score(scenarios[res["i"]], res)
        total = sweep.totals(args.n, scores)
        results.append({"margin": m, **total,
                        "flights": [{"ratio": s.get("ratio"), "clearance": s.get("clearance"), "ok": s.get("ok")} for s in scores]})
        print(f"margin {m:g}: succeeded {total['succeeded']}/{args.n}, jammed {total['jammed']}, worst clearance "
              f"{total['worst_clearance_m']} m, path ratio {total['path_ratio']} (worst vehicle {total['path_ratio_worst']}), "
              f"time ratio {total['time_ratio']}", flush=True)
    if args.plot:
        plot(results, Path(args.plot), args.seed, args.closed_loop)
        print(f"figure written to {args.plot}")
    if args.json:
        print(json.dumps({"margins": [{k: v for k, v in r.items() if k != "flights"} for r in results]}))
    return 0 if all(r["succeeded"] == args.n for r in results) else 1


def _closed_loop(scenarios: list[Any], margin: float, workers: int) -> list[tuple[int, dict[str, Any]]]:
    """Each scenario flown by ``gcs.cli.closedloop`` in ``workers`` spawned processes."""
    import multiprocessing
    from concurrent.futures import ProcessPoolExecutor

    from gcs.cli import closedloop

    docs = [sc.model_dump_json() for sc in scenarios]
    with ProcessPoolExecutor(max_workers=workers, mp_context=multiprocessing.get_context("spawn")) as pool:
        return list(pool.map(closedloop.fly_scored, range(len(docs)), docs, [margin] * len(docs)))


def plot(results: list[dict[str, Any]], path: Path, seed: int, closed_loop: bool = False) -> None:
    """Path ratio against minimum clearance: each flight a dot, each margin's pooled ratio at its worst clearance a star."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(7, 4.5))
    for k, r in enumerate(results):
        pts = [(f["clearance"], f["ratio"]) for f in r["flights"] if f["clearance"] is not None and f["ratio"] is not None]
        colour = f"C{k}"
        if pts:
            ax.scatter(*zip(*pts), s=12, alpha=0.5, color=colour)
        if r["worst_clearance_m"] is not None and r["path_ratio"] is not None:
            ax.scatter([r["worst_clearance_m"]], [r["path_ratio"]], marker="*", s=180, color=colour, edgecolor="k",
                       label=f"margin {r['margin']:g}: pooled {r['path_ratio']:.3f}, {r['jammed']} jammed")
    ax.axvline(0.0, color="r", lw=0.8)
    ax.set_xlabel("minimum clearance to a true danger disc in the flight (m)")
    ax.set_ylabel("path ratio (flown / known-jammer optimum)")
    how = "closed-loop flights (gcs.cli.closedloop)" if closed_loop else "sweep flights"
    ax.set_title(f"what safety costs: {len(results[0]['flights'])} {how} of seed {seed} per margin", fontsize=9)
    ax.legend(fontsize=8)
    ax.grid(alpha=0.3)
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
