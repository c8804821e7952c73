"""``antijam demo``: start the stub and the GCS together, fly a scenario, write a report.

Default scenario: the paper's (``models.world.scenario.Scenario()``, the same as
scenarios/paper.toml); default output: a fresh folder ``runs/<timestamp>/``. Writes
``report.json`` (DESIGN "Demo report"), ``run.tlog`` and ``snapshots.png`` when the
fan-out modules are there, and exits by itself.
"""
from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path
from typing import Any

from gcs.cli import CliError
from models.world.scenario import Scenario, ScenarioError, load_scenario, scenario_schema


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--scenario", metavar="FILE", help="scenario file (TOML or JSON); default: the paper scenario")
    parser.add_argument("--out", metavar="DIR", help="output folder (default: a fresh runs/<timestamp>/)")
    parser.add_argument("--speed", type=float, default=10.0, help="simulated seconds per wall second (default 10)")
    parser.add_argument("--no-avoidance", action="store_true", help="fly straight to the target (to see a vehicle jammed)")
    parser.add_argument("--print-schema", action="store_true", help="print the scenario file's JSON Schema and exit")
    parser.add_argument("--quiet", action="store_true", help="no progress lines")


def _out_dir(arg: str | None) -> Path:
    if arg:
        return Path(arg)
    stamp = time.strftime("%Y%m%d-%H%M%S")
    base = Path("runs") / stamp
    p, i = base, 1
    while p.exists():
        p, i = Path(f"{base}-{i}"), i + 1
    return p


def _sinks(out: Path, cfg_swarm: str = "default") -> list[Any]:
    """The .tlog sink when gcs.edge.tlog is there (zenoh is left to ``antijam gcs``)."""
    try:
        from gcs.edge.tlog import TlogSink
    except ImportError:
        return []
    return [TlogSink(out / "run.tlog")]


def _figures(out: Path, say: Any) -> None:
    try:
        from gcs.view import figures
    except ImportError:
        return
    try:
        figures.snapshots_png(out)  # type: ignore[attr-defined]
        say(f"wrote {out / 'snapshots.png'}")
    except Exception as e:  # figures are a bonus; the report is the result
        say(f"no snapshots.png: {type(e).__name__}: {e}")


def run(args: argparse.Namespace) -> int:
    if args.print_schema:
        print(scenario_schema())
        return 0
    if not args.speed > 0:
        raise CliError(f"--speed: must be > 0, got {args.speed}")
    try:
        scenario = load_scenario(args.scenario) if args.scenario else Scenario()
    except ScenarioError as e:
        raise CliError(str(e)) from None
    from gcs.app.run import RunError, fly

    out = _out_dir(args.out)
    say = (lambda s: None) if args.quiet else (lambda s: print(s, flush=True))
    say(f"antijam demo: {scenario.swarm.vehicles} vehicles, {len(scenario.jammers)} jammer(s), speed x{args.speed:g}, output {out}")
    out.mkdir(parents=True, exist_ok=True)
    try:
        res = fly(scenario, out, args.speed, sinks=_sinks(out), avoidance=not args.no_avoidance, progress=say)
    except RunError as e:
        raise CliError(str(e)) from None
    _figures(out, say)
    r = res.report
    print(f"reached {len(r['reached'])}/{r['vehicles']}, jammed {r['jammed']}, regrouped {r['regrouped']}, "
          f"min clearance {r['min_clearance_m']} m, mission {r['mission_time_s']} s, "
          f"uploads {json.dumps(r['uploads'])}; wall {res.wall_s:.1f} s")
    print(f"wrote {out / 'report.json'}")
    sys.stdout.flush()
    return 0
