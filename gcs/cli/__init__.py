"""The ``antijam`` command line: one entry point, one module per command.

Each command module has ``add_arguments(parser)`` and ``run(args) -> int`` and is
imported only when its command runs (torch and zenoh are slow to import). Bad input
anywhere raises ``CliError``: one line on stderr, exit status 2.
"""
from __future__ import annotations

import argparse
import importlib
import os
import signal
import sys
import threading
from typing import Any

# name -> (module, one-line help)
COMMANDS: dict[str, tuple[str, str]] = {
    "demo": ("gcs.cli.demo", "start the stub and the GCS together, fly a scenario, write a report"),
    "sitl": ("sitl_stub", "run the SITL stub alone, until interrupted"),
    "gcs": ("gcs.cli.daemon", "run the ground-control daemon against the endpoints in its config"),
    "watch": ("gcs.cli.watch", "live view of what the GCS publishes over zenoh"),
    "sweep": ("gcs.cli.sweep", "fly N seeded random scenarios and score them"),
    "margins": ("gcs.cli.margins", "the sweep at several margin settings: path ratio against clearance"),
    "estimate": ("gcs.cli.estimate", "jammer estimates for JSON-line snapshots on stdin"),
    "train": ("gcs.cli.train", "train the GCN jammer estimator"),
    "eval": ("gcs.cli.evaluate", "accuracy table of the estimators against baselines"),
    "bench": ("gcs.cli.bench", "performance table"),
    "plot": ("gcs.cli.plot", "figures from a run's .tlog or folder"),
    "router": ("gcs.cli.router", "a zenoh router for multi-process deployments"),
    "command": ("gcs.cli.operator_command", "send one authenticated operator command (set-target, hold, resume, abort)"),
    "keygen": ("gcs.cli.keygen", "make a swarm key file (operator commands; also turns on MAVLink signing)"),
}


class CliError(Exception):
    """Bad input to a command: printed as one line, exit status 2."""


def stop_on_signals() -> threading.Event:
    """SIGTERM and SIGINT set the returned flag (``antijam demo``, ``antijam sweep``): a flight ends at its
    next tick, its stub stopped and its report written (``gcs.app.run.fly``'s ``stop``), and the command
    ends with what is known (exit 130). A second signal raises KeyboardInterrupt at once, for a flight that
    no longer ticks. Call it from the main thread (``signal.signal``'s rule)."""
    stop = threading.Event()

    def handler(signum: int, frame: Any) -> None:
        if stop.is_set():
            raise KeyboardInterrupt
        stop.set()

    signal.signal(signal.SIGTERM, handler)
    signal.signal(signal.SIGINT, handler)
    return stop


def _usage() -> str:
    width = max(len(n) for n in COMMANDS)
    lines = ["usage: antijam COMMAND [options]   (antijam COMMAND --help for each)", "", "commands:"]
    lines += [f"  {n.ljust(width)}  {h}" for n, (_, h) in COMMANDS.items()]
    return "\n".join(lines)


def main(argv: list[str] | None = None) -> int:
    argv = list(sys.argv[1:] if argv is None else argv)
    if not argv or argv[0] in ("-h", "--help"):
        print(_usage())
        return 0 if argv else 2
    name, rest = argv[0], argv[1:]
    if name not in COMMANDS:
        print(f"antijam: error: unknown command {name!r}; known: {', '.join(COMMANDS)}", file=sys.stderr)
        return 2
    module, help_text = COMMANDS[name]
    if name == "sitl":
        # gcs never imports sitl_stub: the stub is its own program.
        os.execv(sys.executable, [sys.executable, "-m", module, *rest])
    mod = importlib.import_module(module)
    # a module's EPILOG (e.g. estimate's input format) is shown by --help as written
    parser = argparse.ArgumentParser(prog=f"antijam {name}", description=help_text, epilog=getattr(mod, "EPILOG", None),
                                     formatter_class=argparse.RawDescriptionHelpFormatter)
    mod.add_arguments(parser)
    args = parser.parse_args(rest)
    try:
        return int(mod.run(args) or 0)
    except CliError as e:
        print(f"antijam {name}: error: {e}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        return 130

