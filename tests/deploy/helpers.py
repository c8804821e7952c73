"""Checks shared by the deploy tests: is an argv a real antijam command with valid arguments?"""
from __future__ import annotations

import argparse
import importlib
import subprocess
import sys
from pathlib import Path

from gcs.cli import COMMANDS

ANTIJAM = str(Path(sys.executable).with_name("antijam"))


def check_antijam_argv(args: list[str]) -> None:
    """Fail (AssertionError) unless ``antijam *args`` names a command and its options parse."""
    assert args and args[0] in COMMANDS, f"{args[:1]} is not an antijam command"
    name, rest = args[0], args[1:]
    module, _ = COMMANDS[name]
    if name == "sitl":
        # the stub is its own program: check its options against its --help
        r = subprocess.run([ANTIJAM, "sitl", "--help"], capture_output=True, text=True, timeout=60)
        assert r.returncode == 0, r.stderr
        for opt in (a for a in rest if a.startswith("--")):
            assert opt in r.stdout, f"{opt} is not an option of antijam sitl"
        return
    parser = argparse.ArgumentParser(prog=f"antijam {name}", exit_on_error=False)
    importlib.import_module(module).add_arguments(parser)
    try:
        parser.parse_args(rest)
    except (argparse.ArgumentError, SystemExit) as e:
        raise AssertionError(f"antijam {' '.join(args)}: {e}") from None
