"""``antijam bench [--quick | --smoke] [--json] [--out FILE] [--only NAMES]``: the performance table.

Runs the benchmarks of ``gcs.bench`` in the order of issue 7 (tick latency, ingest,
mission upload, fan-out, simulation speed), each against a baseline measured in the
same run. Progress goes to stderr, the Markdown table to stdout; ``--json`` prints
one JSON object as the last line (``tick_ms`` keyed by swarm size, ``ingest`` with
``gcs_msgs_per_s``, ``pymavlink_msgs_per_s`` and ``ratio``), ``--out`` writes it to a
file. A benchmark that fails is reported in its row and in ``errors``; the others run.

``--smoke`` runs every benchmark at its smallest (a few ticks, a fraction of a second of
traffic): it proves each one runs end to end and fills its row, for the test suite; its
figures are too short to quote (the README's come from ``--quick`` or the full run).
"""
from __future__ import annotations

import argparse
import json
import sys
import time
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from gcs.cli import CliError

NAMES = ("tick", "ingest", "upload", "fanout", "simspeed")


@dataclass(frozen=True)
class Preset:
    """How much of each benchmark a run does (wall seconds of traffic, repeats)."""

    ticks: dict[int, int]  # swarm size -> control ticks flown (the first is reported apart)
    graph_repeats: int
    ingest_s: float  # seconds of 1,000-vehicle traffic per round
    ingest_rounds: int
    ingest_idle_s: float  # a receiver stops after this long without a frame
    upload: str  # gcs.bench.upload.CASES: which rows, how many runs each
    fanout_s: float  # seconds each fan-out sender drives
    fanout_settle_s: float  # for the tail of each drive to arrive, and the second session's routes
    simspeed_s: float  # wall seconds the stub is clocked, per swarm size


PRESETS = {
    "full": Preset({6: 200, 50: 160, 200: 100, 1000: 60}, 10, 3.0, 3, 0.4, "full", 5.0, 0.5, 10.0),
    "quick": Preset({6: 30, 50: 16, 200: 8, 1000: 4}, 3, 1.0, 1, 0.4, "quick", 2.0, 0.5, 3.0),
    "smoke": Preset({6: 4, 50: 3, 200: 2, 1000: 2}, 1, 0.25, 1, 0.15, "smoke", 0.5, 0.25, 0.5),
}


def add_arguments(p: argparse.ArgumentParser) -> None:
    size = p.add_mutually_exclusive_group()
    size.add_argument("--quick", action="store_true", help="a short run (under a minute): fewer ticks, rounds and sizes")
    size.add_argument("--smoke", action="store_true",
                      help="every benchmark at its smallest (seconds each): checks they run; figures not for quoting")
    p.add_argument("--json", action="store_true", help="also print the results as one JSON object on the last line")
    p.add_argument("--out", metavar="FILE", help="write the results as JSON to FILE")
    p.add_argument("--only", metavar="NAMES", help=f"comma-separated subset of {','.join(NAMES)}")


def _say(line: str) -> None:
    print(f"[bench] {line}", file=sys.stderr, flush=True)


def _selected(only: str | None) -> list[str]:
    if not only:
        return list(NAMES)
    names = [n.strip() for n in only.split(",") if n.strip()]
    bad = [n for n in names if n not in NAMES]
    if bad or not names:
        raise CliError(f"--only: unknown benchmark {', '.join(bad) or repr(only)}; known: {', '.join(NAMES)}")
    return names


def _tick(res: dict[str, Any], pre: Preset) -> None:
    from gcs.bench import tick

    _say("tick: loading the tracker (torch, GCN weights)")
    tracker = tick.make_tracker()
    res["tick_ms"] = {}
    for n, ticks in pre.ticks.items():
        res["tick_ms"][str(n)] = tick.run_ticks(n, ticks, tracker, _say)
        t = res["tick_ms"][str(n)]
        _say(f"tick N={n}: median {t['median']} ms, p99 {t['p99']} ms (CPU median {t['cpu_median']} ms)")
    res["graph"] = [tick.graph_costs(n, pre.graph_repeats) for n in pre.ticks]


def _ingest(res: dict[str, Any], pre: Preset) -> None:
    from gcs.bench import ingest

    res["ingest"] = ingest.run_ingest(pre.ingest_s, pre.ingest_rounds, _say, pre.ingest_idle_s)


def _upload(res: dict[str, Any], pre: Preset) -> None:
    from gcs.bench import upload

    res["upload"] = upload.run_uploads(pre.upload, _say)


def _fanout(res: dict[str, Any], pre: Preset) -> None:
    from gcs.bench import fanout

    res["fanout"] = fanout.run_fanout(pre.fanout_s, _say, pre.fanout_settle_s)


def _simspeed(res: dict[str, Any], pre: Preset) -> None:
    from gcs.bench import simspeed

    res["simspeed"] = simspeed.run_simspeed(pre.simspeed_s, _say)


RUNNERS: dict[str, Callable[[dict[str, Any], Preset], None]] = {
    "tick": _tick, "ingest": _ingest, "upload": _upload, "fanout": _fanout, "simspeed": _simspeed,
}


def run(args: argparse.Namespace) -> int:
    from gcs.bench import report
    from gcs.bench.stats import reference_ms

    names = _selected(args.only)
    if args.out:
        out = Path(args.out)
        if out.exists() and out.is_dir():
            raise CliError(f"--out {args.out}: is a directory")
    preset = "smoke" if args.smoke else "quick" if args.quick else "full"
    res: dict[str, Any] = {"quick": bool(args.quick), "preset": preset, "machine": report.machine(),
                           "reference_ms": reference_ms(), "errors": {}}
    t0 = time.monotonic()
    for name in names:
        _say(f"{name}: start")
        t1 = time.monotonic()
        try:
            RUNNERS[name](res, PRESETS[preset])
        except Exception as e:  # one failed benchmark must not hide the others
            res["errors"][name] = f"{type(e).__name__}: {e}".splitlines()[0]
            _say(f"{name}: failed: {res['errors'][name]}")
        _say(f"{name}: done in {time.monotonic() - t1:.1f} s")
    res["goals"] = report.goals(res)
    res["wall_s"] = round(time.monotonic() - t0, 1)
    print(report.markdown(res), end="")
    text = json.dumps(res, default=float)
    if args.out:
        try:
            Path(args.out).write_text(text + "\n", encoding="utf-8")
        except OSError as e:
            raise CliError(f"--out {args.out}: {e.strerror or e}") from None
    if args.json:
        print(text)
    return 0
