"""``antijam router``: a zenoh router from the Python package, for deployments with many
GCS processes and watchers (they connect to it in client mode). zenohd does the same
where it is installed; both read the same json5 config."""
from __future__ import annotations

import argparse
import json
import os
import re
import signal
import sys
import threading

from gcs.cli import CliError


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--config", help="zenoh json5 config file (default: router mode, no multicast scouting)")
    parser.add_argument(
        "--listen", action="append", default=None, metavar="ENDPOINT",
        help="endpoint to listen on, e.g. tcp/127.0.0.1:7447 (repeatable; overrides the config's)",
    )


def zenoh_reason(err: Exception) -> str:
    """zenoh's error text on one line, without the Rust source location it appends."""
    text = str(err).splitlines()[0] if str(err) else type(err).__name__
    return re.sub(r"\s+at \S+\.rs:\d+\.?$", "", text)


def router_config(config_path: str | None, listen: list[str] | None):  # -> zenoh.Config
    """The router's zenoh config: the file if given, forced to router mode, with ``listen`` applied."""
    import zenoh

    if config_path and not os.path.isfile(config_path):
        raise CliError(f"{config_path}: no such file")
    try:
        conf = zenoh.Config.from_file(config_path) if config_path else zenoh.Config()
    except Exception as e:  # zenoh raises its own error types for invalid files
        raise CliError(f"{config_path}: not a valid zenoh config: {zenoh_reason(e)}") from None
    conf.insert_json5("mode", json.dumps("router"))
    if not config_path:
        conf.insert_json5("scouting/multicast/enabled", "false")
        listen = listen or ["tcp/127.0.0.1:7447"]
    if listen:
        conf.insert_json5("listen/endpoints", json.dumps(listen))
    return conf


def run(args: argparse.Namespace) -> int:
    import zenoh

    conf = router_config(args.config, args.listen)
    try:
        session = zenoh.open(conf)
    except Exception as e:
        raise CliError(f"cannot start the router: {zenoh_reason(e)}") from None
    stop = threading.Event()
    for sig in (signal.SIGINT, signal.SIGTERM):
        signal.signal(sig, lambda *_: stop.set())
    endpoints = json.loads(conf.get_json("listen/endpoints"))
    print(f"antijam router {session.zid()} listening on {', '.join(endpoints)}", file=sys.stderr, flush=True)
    stop.wait()
    session.close()
    return 0
