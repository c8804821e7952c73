"""``antijam gcs --config FILE``: the ground-control daemon against the endpoints in its config."""
from __future__ import annotations

import argparse

from gcs.cli import CliError
from gcs.app.config import ConfigError, config_schema, load_config


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--config", metavar="FILE", help="GCS config (TOML); default: built-in defaults plus ANTIJAM_GCS_* variables")
    parser.add_argument("--print-schema", action="store_true", help="print the config file's JSON Schema and exit")
    parser.add_argument("--quiet", action="store_true", help="no progress lines")


def run(args: argparse.Namespace) -> int:
    if args.print_schema:
        print(config_schema())
        return 0
    try:
        cfg = load_config(args.config)
    except ConfigError as e:
        raise CliError(str(e)) from None
    if not cfg.endpoints:
        raise CliError(f"{args.config or '<defaults>'}: endpoints: no MAVLink endpoint configured")
    from gcs.app.assembly import run_daemon

    return run_daemon(cfg, quiet=args.quiet)
