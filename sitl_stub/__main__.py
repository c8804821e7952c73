"""``antijam sitl``: the SITL stub as its own program (gcs/cli/__init__.py execs ``python -m sitl_stub``).

Serves until SIGINT/SIGTERM (or ``--duration`` simulated seconds), printing a progress
line to stderr every ~10 simulated seconds and the input counters at exit, unless
``--quiet``. Bad input: one line ``antijam sitl: error: ...`` and exit status 2.

Signing (MAVLink 2): the swarm key comes from ``--signing-key-file`` or the environment
(``ANTIJAM_SWARM_KEY``, 64 hex digits; ``ANTIJAM_SWARM_PASSPHRASE``, hashed as
MAVProxy's ``signing setup``). With a key every vehicle signs what it sends;
``--require-signing`` also makes it ignore what is not validly signed.
"""
from __future__ import annotations

import argparse
import os
import signal
import sys
from collections.abc import Sequence
from pathlib import Path

from gcs.protocol.signing import SigningConfig, SigningKeyError, swarm_key, unreadable_key_file
from models.world.scenario import Scenario, ScenarioError, load_scenario, scenario_schema

PROG = "antijam sitl"


def build_parser() -> argparse.ArgumentParser:
    """The command line of ``antijam sitl``."""
    p = argparse.ArgumentParser(prog=PROG, description="run the SITL stub alone: N simulated vehicles, each a "
                                "MAVLink 2 endpoint on UDP 127.0.0.1:(base-port + i), behind the scenario's jammers")
    p.add_argument("--scenario", metavar="FILE", help="scenario file (TOML or JSON); default: the paper's scenario")
    p.add_argument("--base-port", type=int, default=14540, metavar="P", help="UDP port of vehicle 1 (default 14540)")
    p.add_argument("--speed", type=float, default=1.0, metavar="X", help="simulated clock speed, X times real time")
    p.add_argument("--duration", type=float, default=None, metavar="S", help="stop after S simulated seconds")
    p.add_argument("--truth-out", metavar="FILE", help="write the ground truth JSON here (once a simulated second)")
    p.add_argument("--print-schema", action="store_true", help="print the scenario file's JSON Schema and exit")
    p.add_argument("--quiet", action="store_true", help="no progress lines")
    p.add_argument("--signing-key-file", metavar="F",
                   help="MAVLink 2 signing key (64 hex digits or 32 raw bytes); default: $ANTIJAM_SWARM_KEY "
                   "(hex) or $ANTIJAM_SWARM_PASSPHRASE; with a key every frame sent is signed")
    p.add_argument("--require-signing", action="store_true",
                   help="ignore unsigned, wrongly signed and replayed frames (needs a key)")
    p.add_argument("--signing-link-id", type=int, default=0, metavar="N", help="link id in signatures (0..255)")
    p.add_argument("--autopilot", choices=("ardupilot", "px4"), default=None,
                   help="make every vehicle this autopilot (modes, take-off, mission protocol rules), whatever the "
                        "scenario's swarm.autopilot says (default: the scenario's; docs/MAVLINK.md)")
    return p


def _fail(msg: str) -> int:
    print(f"{PROG}: error: {msg}", file=sys.stderr)
    return 2


def _check(args: argparse.Namespace) -> str | None:
    if not 0 < args.speed <= 1000:
        return f"--speed: must be in (0, 1000], got {args.speed}"
    if not 0 <= args.base_port <= 65535:
        return f"--base-port: must be a UDP port 0..65535, got {args.base_port}"
    if args.duration is not None and not args.duration > 0:
        return f"--duration: must be > 0 simulated seconds, got {args.duration}"
    if not 0 <= args.signing_link_id <= 255:
        return f"--signing-link-id: must be 0..255, got {args.signing_link_id}"
    return None


def _key_file(path: str) -> tuple[str, bytes]:
    """The key file's name and bytes: the stub reads it here, the protocol's ``swarm_key`` parses it."""
    try:
        return path, Path(path).read_bytes()
    except OSError as e:
        raise unreadable_key_file(path, e) from None


def _signing(args: argparse.Namespace) -> SigningConfig | None:
    """The signing configuration from the key file or environment; raises SigningKeyError."""
    key = swarm_key(_key_file(args.signing_key_file) if args.signing_key_file else None, os.environ)
    if key is None:
        if args.require_signing:
            raise SigningKeyError("--require-signing: no key: give --signing-key-file or set $ANTIJAM_SWARM_KEY")
        return None
    return SigningConfig(key, require=args.require_signing, link_id=args.signing_link_id)


def main(argv: Sequence[str] | None = None) -> int:
    """Run the stub; returns the exit status."""
    args = build_parser().parse_args(argv)
    if args.print_schema:
        print(scenario_schema())
        return 0
    bad = _check(args)
    if bad:
        return _fail(bad)
    try:
        scenario = load_scenario(args.scenario) if args.scenario else Scenario()
    except ScenarioError as e:
        return _fail(str(e))
    try:
        signing = _signing(args)
    except SigningKeyError as e:
        return _fail(str(e))
    from sitl_stub.server import PortInUseError, Stub  # after the quick paths: pymavlink is slow to import

    progress = None if args.quiet else (lambda line: print(line, file=sys.stderr, flush=True))
    try:
        stub = Stub(scenario, args.base_port, args.speed, truth_out=args.truth_out, progress=progress, signing=signing,
                    autopilot=args.autopilot)
    except PortInUseError as e:
        return _fail(e.strerror or str(e))
    except OSError as e:
        return _fail(f"cannot open UDP ports from {args.base_port}: {e.strerror or e}")
    signal.signal(signal.SIGINT, lambda *_: stub.stop())
    signal.signal(signal.SIGTERM, lambda *_: stub.stop())
    try:
        stub.serve(args.duration)
    except OSError as e:
        return _fail(f"--truth-out {args.truth_out}: {e.strerror or e}")
    finally:
        stub.close()
    return 0


if __name__ == "__main__":
    sys.exit(main())
