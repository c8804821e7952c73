"""The daemon's log lines: one per event, timestamped, as text or as JSON lines for scripts.

``antijam gcs`` prints ``2026-01-31T12:00:00.123Z antijam gcs: alert: ...``; with
``--log-json`` each line is ``{"ts": "...", "msg": "..."}`` instead (the exit summary is
``{"ts": ..., "summary": {...}}``); ``--quiet`` prints only the summary. Wall-clock
stamps in UTC: this is what an operator correlates with other logs, not vehicle time.
"""
from __future__ import annotations

import json
import sys
import time
from collections.abc import Callable
from typing import Any, TextIO


def utc_stamp(wall_s: float) -> str:
    """ISO 8601 UTC with milliseconds, e.g. ``2026-01-31T12:00:00.123Z``."""
    return time.strftime("%Y-%m-%dT%H:%M:%S", time.gmtime(wall_s)) + f".{int(wall_s * 1000) % 1000:03d}Z"


class LogLines:
    """Where the daemon's lines go (stdout by default), in the form chosen."""

    def __init__(self, prog: str = "antijam gcs", quiet: bool = False, as_json: bool = False,
                 stream: TextIO | None = None, clock: Callable[[], float] = time.time) -> None:
        self.prog, self.quiet, self.as_json = prog, quiet, as_json
        self.stream, self.clock = stream or sys.stdout, clock

    def __call__(self, text: str) -> None:
        """One event or status line (nothing with ``quiet``)."""
        if not self.quiet:
            self._write({"msg": text}, text)

    def summary(self, doc: dict[str, Any]) -> None:
        """The exit summary: always written, JSON in both forms."""
        self._write({"summary": doc}, f"summary {json.dumps(doc, separators=(',', ':'))}")

    def _write(self, fields: dict[str, Any], text: str) -> None:
        ts = utc_stamp(self.clock())
        line = json.dumps({"ts": ts, **fields}) if self.as_json else f"{ts} {self.prog}: {text}"
        self.stream.write(line + "\n")
        self.stream.flush()
