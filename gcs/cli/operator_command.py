"""``antijam command``: send one authenticated operator command to the GCS, print its answer.

    antijam command set-target 250 10      # new formation centre (local m)
    antijam command hold | resume | abort   # loiter / continue / return home

The request is signed with the swarm key (``--key-file``, else ``$ANTIJAM_SWARM_KEY``,
hex; read by ``gcs.edge.keys``; ``$ANTIJAM_OPERATOR_KEY`` where the operators have a root
of their own) as ``gcs.edge.operator_request`` describes, and sent as a zenoh query on
``antijam/<swarm>/command`` (``gcs.edge.operator_channel``). Every GCS part's signed
answer goes to stdout, one line each: ``accepted: <reason>`` or ``refused: <reason>``,
led by ``part <zenoh id>:`` when several parts answered (``--json``: one reply document a
line). Replies not signed with the key are ignored (said on stderr). Exit status: 0 every
part accepted, 1 one refused, 2 bad input, 3 no answer.
"""
from __future__ import annotations

import argparse
import getpass
import json
import os
import sys

from gcs.cli import CliError

EXIT_REFUSED = 1
EXIT_NO_ANSWER = 3


# The longest wait for an answer (s): an operator command's answer is due in seconds.
MAX_TIMEOUT_S = 600.0


def add_arguments(parser: argparse.ArgumentParser) -> None:
    from gcs.edge.fanout import DEFAULT_CONNECT
    from gcs.edge.operator_request import COMMANDS

    parser.epilog = "exit status: 0 accepted, 1 refused, 2 bad input, 3 no answer"
    parser.add_argument("action", choices=COMMANDS, help="what the swarm should do")
    parser.add_argument("coords", nargs="*", type=float, metavar="X Y", help="set-target: the new target, local east and north (m)")
    parser.add_argument("--swarm", default="default", help="swarm name in the keys (default: default)")
    parser.add_argument("--connect", default=DEFAULT_CONNECT, help=f"zenoh endpoint of the GCS or router (default {DEFAULT_CONNECT})")
    parser.add_argument("--config", metavar="FILE", help="zenoh json5 config file (replaces --connect; e.g. user/password for a router)")
    parser.add_argument("--key-file", metavar="F", help="swarm key file, 64 hex digits (default: $ANTIJAM_SWARM_KEY, else $ANTIJAM_SWARM_PASSPHRASE)")
    parser.add_argument("--operator", default=None, help="your name in the GCS's command log (default: the login name)")
    parser.add_argument("--timeout", type=float, default=5.0, metavar="S", help="seconds to wait for the answer (default 5)")
    parser.add_argument("--json", action="store_true", help="print the reply document as JSON")


def _command_args(args: argparse.Namespace) -> dict[str, float]:
    if args.action == "set-target":
        if len(args.coords) != 2:
            raise CliError(f"set-target: takes X Y (two numbers, m), got {len(args.coords)}")
        return {"x": args.coords[0], "y": args.coords[1]}
    if args.coords:
        raise CliError(f"{args.action}: takes no arguments, got {len(args.coords)}")
    return {}


def _operator_name(args: argparse.Namespace) -> str:
    if args.operator:
        return args.operator
    try:
        return getpass.getuser()
    except (KeyError, OSError):
        return "operator"


def run(args: argparse.Namespace) -> int:
    from gcs.edge.fanout import FanoutError, check_swarm, open_session, session_config
    from gcs.edge.keys import SigningKeyError, load_operator_root
    from gcs.edge.operator_channel import send_to_parts
    from gcs.edge.operator_request import OperatorError, check_args, check_operator

    if not 0 < args.timeout <= MAX_TIMEOUT_S:  # inf or 1e300 overflowed zenoh's timeout
        raise CliError(f"--timeout: must be > 0 and at most {MAX_TIMEOUT_S:g} seconds, got {args.timeout}")
    cmd_args = _command_args(args)
    try:
        check_swarm(args.swarm)
        check_args(args.action, cmd_args)
        operator = check_operator(_operator_name(args))
        key = load_operator_root(args.key_file, os.environ)
    except (FanoutError, OperatorError, SigningKeyError) as e:
        raise CliError(str(e)) from None
    if key is None:
        raise CliError("no swarm key: give --key-file F or set ANTIJAM_SWARM_KEY (hex) or ANTIJAM_SWARM_PASSPHRASE")
    try:
        conf = session_config(args.config, connect=None if args.config else args.connect)
        session = open_session(conf, f"command, connect {args.config or args.connect}")
    except FanoutError as e:
        raise CliError(str(e)) from None
    try:
        replies = send_to_parts(session, args.swarm, args.action, cmd_args, key, operator, args.timeout)
    except OperatorError as e:
        print(f"antijam command: {e}", file=sys.stderr)
        return EXIT_NO_ANSWER
    finally:
        session.close()
    for reply in replies:
        if args.json:
            print(json.dumps(reply, separators=(",", ":")))
        else:
            lead = f"part {reply['part']}: " if len(replies) > 1 else ""
            print(f"{lead}{'accepted' if reply['accepted'] else 'refused'}: {reply['reason']}")
    return 0 if all(r["accepted"] for r in replies) else EXIT_REFUSED
