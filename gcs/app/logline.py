"""The daemon's log lines: one per event, timestamped, as text or as JSON lines for scripts.

What the GCS decided is readable from them (docs/RELIABILITY.md "The decision log"): each
plan and the zones that made it, each caution (slow-down) with its reason and its end,
each upload's outcome (ACCEPTED with its time, resends and attempt, or the failure), each
speed command with the speed measured then. ``event_line`` turns a station event into its line.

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

from gcs.fleet.events import (MissionReadBack, MissionUploaded, ModeNotSet, PlanSent, ReadBackFailed, SpeedNotSet,
                              SpeedSet, SpeedTooFast, TakeoffFailed, UploadAttemptFailed, UploadGaveUp)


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


# The log line of each station event worth one (a reposition is not: dozens a flight).
_EVENT_LINES: dict[type, str] = {
    UploadAttemptFailed: "vehicle {e.sysid}: upload of mission v{e.version} failed ({e.reason}), trying again",
    UploadGaveUp: "vehicle {e.sysid}: upload of mission v{e.version} given up",
    TakeoffFailed: "vehicle {e.sysid}: take-off step {e.step} failed after {e.attempts} tries: {e.reason}",
    ModeNotSet: "vehicle {e.sysid}: mode {e.mode} not set after {e.attempts} tries: {e.reason}",
    MissionReadBack: "vehicle {e.sysid}: mission read back ({e.items} items), flown on",
    ReadBackFailed: "vehicle {e.sysid}: mission read-back failed: {e.reason}",
    SpeedNotSet: "vehicle {e.sysid}: DO_CHANGE_SPEED {e.speed_mps:.1f} m/s not set: {e.reason}",
    SpeedTooFast: "vehicle {e.sysid}: measured {e.measured_mps:.1f} m/s, told {e.told_mps:.1f} m/s",
}


def event_line(ev: Any) -> str | None:
    """The log line of one station event, or None."""
    if isinstance(ev, PlanSent):
        route = " ".join(f"({x:.0f}, {y:.0f})" for x, y in ev.waypoints)  # local metres: a flight read from its log
        return f"plan ({ev.reason}) for vehicle {ev.sysid}: {len(ev.waypoints)} waypoint(s) {route}".rstrip()
    if isinstance(ev, MissionUploaded):
        after = f", {ev.reaction_s:.2f} s after the tick" if ev.reaction_s is not None else ""
        return (f"vehicle {ev.sysid}: mission v{ev.version} uploaded: ACCEPTED in {ev.elapsed_s:.2f} s, "
                f"{ev.retries} resend(s), attempt {ev.attempt}{after}")
    if isinstance(ev, SpeedSet):
        measured = f"{ev.measured_mps:.1f} m/s" if ev.measured_mps is not None else "not yet"
        return (f"vehicle {ev.sysid}: DO_CHANGE_SPEED {ev.speed_mps:.1f} m/s ACCEPTED ({ev.why}; "
                f"measured {measured}; {ev.retries} resend(s))")
    fmt = _EVENT_LINES.get(type(ev))
    return fmt.format(e=ev) if fmt is not None else None
