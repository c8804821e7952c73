"""``antijam plot RUN.tlog`` (or the run folder): the paper's figures from a log afterwards.

Writes ``snapshots.png`` (Fig. 5 style, a panel every 10 s) and
``error-vs-distance.png`` next to the log, or into ``--out``. The true jammers come
from ``--scenario FILE``, else the run folder's ``scenario.json``, else its
``truth.json``; the GCS's estimates come from the log itself (sysid 255 frames,
docs/MAVLINK.md).
"""
from __future__ import annotations

import argparse
from pathlib import Path

from gcs.cli import CliError


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("run", metavar="RUN", help="a run's .tlog, or the run folder holding run.tlog")
    parser.add_argument("--scenario", metavar="FILE", help="scenario file with the true jammers (default: the run folder's)")
    parser.add_argument("--out", metavar="DIR", help="where to write the PNGs (default: next to the log)")
    parser.add_argument("--every", type=float, default=10.0, metavar="S", help="seconds between snapshots (default 10)")


def _tlog_of(run: Path) -> Path:
    if run.is_dir():
        tlog = run / "run.tlog"
        if not tlog.exists():
            raise CliError(f"{run}: no run.tlog in this folder")
        return tlog
    if not run.exists():
        raise CliError(f"{run}: no such file or folder")
    return run


def run(args: argparse.Namespace) -> int:
    if not args.every > 0:
        raise CliError(f"--every: must be > 0 seconds, got {args.every}")
    tlog = _tlog_of(Path(args.run))
    from gcs.view import figures  # matplotlib is slow to import: only once the input is there
    out = Path(args.out) if args.out else tlog.parent
    try:
        world = figures.world_of_run(tlog.parent, args.scenario)
        out.mkdir(parents=True, exist_ok=True)
        track = figures.read_tlog(tlog, world.home)
        if not track.positions:
            raise figures.FigureError(f"{tlog}: no vehicle positions (GLOBAL_POSITION_INT) in the log")
        snaps = figures.draw_snapshots(track, world, out / "snapshots.png", every_s=args.every)
        errs = figures.draw_error_vs_distance(track, world, out / "error-vs-distance.png")
    except figures.FigureError as e:
        raise CliError(str(e)) from None
    except OSError as e:
        raise CliError(f"{out}: cannot write: {e.strerror or e}") from None
    t0, t1 = track.span
    print(f"{tlog}: {len(track.positions)} vehicles, {len(track.estimates)} estimates, t {t0:.0f}..{t1:.0f} s")
    print(f"wrote {snaps}")
    print(f"wrote {errs}")
    return 0
