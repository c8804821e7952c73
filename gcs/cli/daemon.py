"""``antijam gcs --config FILE``: the ground-control daemon against the endpoints in its config.

Without endpoints it talks to the SITL stub's default ports (``antijam sitl``: six
vehicles on ``udpout:127.0.0.1:14540..14545``), as MAVProxy defaults to 14550. It logs
one timestamped line per event and a status line every 10 s, and ends with a JSON
summary (``gcs.app.logline``). A start that cannot be made (an endpoint that will not
open, a log file that cannot be written, a zenoh address in use) is one line and exit 2.
"""
from __future__ import annotations

import argparse

from gcs.cli import CliError
from gcs.app.config import ConfigError, EndpointModel, config_schema, load_config

# The stub's defaults (sitl_stub: --base-port 14540, six vehicles).
STUB_BASE_PORT = 14540
STUB_VEHICLES = 6


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--config", metavar="FILE", help="GCS config (TOML); default: built-in defaults plus ANTIJAM_GCS_* variables")
    parser.add_argument("--print-schema", action="store_true", help="print the config file's JSON Schema and exit")
    parser.add_argument("--quiet", action="store_true", help="no log lines, only the JSON summary at exit")
    parser.add_argument("--log-json", action="store_true", help="log lines as JSON objects {ts, msg}, for scripts")


def run(args: argparse.Namespace) -> int:
    if args.print_schema:
        print(config_schema())
        return 0
    try:
        cfg = load_config(args.config)
    except ConfigError as e:
        raise CliError(str(e)) from None
    from gcs.app.logline import LogLines

    log = LogLines(quiet=args.quiet, as_json=args.log_json)
    if not cfg.endpoints:
        urls = [f"udpout:127.0.0.1:{STUB_BASE_PORT + i}" for i in range(STUB_VEHICLES)]
        cfg = cfg.model_copy(update={"endpoints": [EndpointModel(url=u) for u in urls]})
        log(f"no endpoints configured: the SITL stub's default ports {urls[0]} .. {urls[-1]}")
    from gcs.app.assembly import run_daemon
    from gcs.edge.fanout import FanoutError
    from gcs.edge.link import LinkError
    from gcs.edge.operator_request import OperatorError
    from gcs.edge.tlog import TlogError

    try:
        return run_daemon(cfg, say=log, summary=log.summary)
    except (LinkError, TlogError, FanoutError, OperatorError, ConfigError) as e:
        raise CliError(str(e)) from None
