"""``antijam demo``: start the stub and the GCS together, fly a scenario, write a report.

Default scenario: the paper's (``models.world.scenario.Scenario()``, the same as
scenarios/paper.toml); default output: a fresh folder ``runs/<timestamp>/``. Writes
``report.json`` (DESIGN "Demo report"), ``run.tlog`` (vehicle-time stamps: a replay runs
at flight speed), ``snapshots.png`` and ``error-vs-distance.png``, plus the stub's
``scenario.json`` and ``truth.json``; it publishes over zenoh on the default endpoint
(``tcp/127.0.0.1:7447``), so ``antijam watch`` beside it shows the flight (a port in use
is said in one line and the demo goes on without). Exit status: 0 when every vehicle
reached the target unjammed, 1 when any did not (the reason on one line, also for a
mission refused up front: a target slot inside a jammer's danger radius), 2 for bad
input. SIGTERM is handled as SIGINT: the flight ends at its next tick, the stub is stopped and
what is known is written (exit 130).
"""
from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path
from typing import Any

from gcs.cli import CliError, stop_on_signals
from models.world.scenario import Scenario, ScenarioError, load_scenario, scenario_schema


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--scenario", metavar="FILE", help="scenario file (TOML or JSON); default: the paper scenario")
    parser.add_argument("--out", metavar="DIR", help="output folder (default: a fresh runs/<timestamp>/)")
    parser.add_argument("--speed", type=float, default=10.0, help="simulated seconds per wall second (default 10)")
    parser.add_argument("--no-avoidance", action="store_true", help="fly straight to the target (to see a vehicle jammed)")
    parser.add_argument("--print-schema", action="store_true", help="print the scenario file's JSON Schema and exit")
    parser.add_argument("--quiet", action="store_true", help="no progress lines")
    parser.add_argument("--zenoh", metavar="ENDPOINT", default=None,
                        help="zenoh endpoint the demo publishes on, for antijam watch (default tcp/127.0.0.1:7447)")
    parser.add_argument("--no-zenoh", action="store_true", help="do not publish over zenoh")


def _out_dir(arg: str | None) -> Path:
    if arg:
        p = Path(arg)
        if p.exists() and not p.is_dir():
            raise CliError(f"--out: {p} is a file, not a folder")
        return p
    stamp = time.strftime("%Y%m%d-%H%M%S")
    base = Path("runs") / stamp
    p, i = base, 1
    while p.exists():
        p, i = Path(f"{base}-{i}"), i + 1
    return p


def _sinks(out: Path, args: argparse.Namespace, say: Any) -> list[Any]:
    """The .tlog, and the zenoh fan-out on the default endpoint (one line and none when it cannot open)."""
    from gcs.edge.tlog import TlogError, TlogSink

    try:
        sinks: list[Any] = [TlogSink(out / "run.tlog")]
    except TlogError as e:
        raise CliError(str(e)) from None
    if args.no_zenoh:
        return sinks
    from gcs.edge.fanout import DEFAULT_LISTEN, FanoutError, ZenohSink

    listen = args.zenoh or DEFAULT_LISTEN
    try:
        sinks.append(ZenohSink(listen=listen))
        say(f"publishing on zenoh {listen}: watch with `antijam watch --connect {listen}`")
    except FanoutError as e:
        print(f"antijam demo: no zenoh fan-out, going on without: {e}", file=sys.stderr, flush=True)
    return sinks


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
    from gcs.app.preflight import refusal
    from gcs.app.run import RunError, fly

    out = _out_dir(args.out)
    why = refusal(scenario, _margin_m())
    if why is not None:
        print(f"antijam demo: {why}", file=sys.stderr)
        return 1
    say = (lambda s: None) if args.quiet else (lambda s: print(s, flush=True))
    say(f"antijam demo: {scenario.swarm.vehicles} vehicles, {len(scenario.jammers)} jammer(s), speed x{args.speed:g}, output {out}")
    try:
        out.mkdir(parents=True, exist_ok=True)
    except OSError as e:
        raise CliError(f"--out: cannot make {out}: {e.strerror}") from None
    stop = stop_on_signals()
    try:
        res = fly(scenario, out, args.speed, sinks=_sinks(out, args, say), avoidance=not args.no_avoidance,
                  progress=say, stop=stop)
    except RunError as e:
        raise CliError(str(e)) from None
    _figures(out, say)
    r = res.report
    print(f"reached {len(r['reached'])}/{r['vehicles']}, jammed {r['jammed']}, regrouped {r['regrouped']}, "
          f"min clearance {r['min_clearance_m']} m, closest two vehicles {r.get('min_separation_m')} m, "
          f"mission {r['mission_time_s']} s, "
          f"uploads {json.dumps(r['uploads'])}, reaction median/max {_reaction(r)}; wall {res.wall_s:.1f} s")
    print(f"wrote {out / 'report.json'}")
    sys.stdout.flush()
    failed = res.failures()
    if failed:
        print(f"antijam demo: failed: {'; '.join(failed)}", file=sys.stderr)
        return 130 if res.interrupted else 1
    return 0


def _margin_m() -> float:
    """The GCS's margin around a danger radius (the config's default)."""
    from gcs.app.config import GcsConfig

    return float(GcsConfig.model_fields["margin_m"].default)


def _reaction(report: dict) -> str:
    """The report's reaction times (tick to ACCEPTED), as one short phrase."""
    r = report.get("reaction_s") or {}
    if not r.get("n"):
        return "none measured"
    return f"{r['median']}/{r['max']} s over {r['n']} missions"
