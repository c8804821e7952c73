"""The daemon's log: one timestamped line per event, a JSON form for scripts, a JSON summary at exit."""
from __future__ import annotations

import io
import json

from gcs.app.logline import LogLines
from gcs.app.logline import event_line
from gcs.fleet.events import MissionUploaded, PlanSent, Repositioned, UploadGaveUp


def test_text_lines_are_timestamped_and_the_summary_is_json() -> None:
    out = io.StringIO()
    log = LogLines(stream=out, clock=lambda: 1_767_225_600.25)  # 2026-01-01T00:00:00.250Z
    log("alert: vehicle 3 lost")
    log.summary({"reached": [1, 2], "uploads": {"done": 6}})
    first, last = out.getvalue().splitlines()
    assert first == "2026-01-01T00:00:00.250Z antijam gcs: alert: vehicle 3 lost"
    assert json.loads(last.split(" summary ", 1)[1]) == {"reached": [1, 2], "uploads": {"done": 6}}


def test_json_lines_and_quiet() -> None:
    out = io.StringIO()
    log = LogLines(stream=out, as_json=True, clock=lambda: 0.0)
    log("plan (initial) for vehicle 1: 3 waypoint(s)")
    log.summary({"ticks": 5})
    docs = [json.loads(l) for l in out.getvalue().splitlines()]
    assert docs == [{"ts": "1970-01-01T00:00:00.000Z", "msg": "plan (initial) for vehicle 1: 3 waypoint(s)"},
                    {"ts": "1970-01-01T00:00:00.000Z", "summary": {"ticks": 5}}]
    quiet = io.StringIO()
    q = LogLines(stream=quiet, quiet=True)
    q("not shown")
    q.summary({"ticks": 1})
    assert len(quiet.getvalue().splitlines()) == 1 and "summary" in quiet.getvalue()


def test_each_event_worth_a_line_has_one() -> None:
    assert event_line(PlanSent(2, 10.0, ((1.0, 2.0), (3.0, 4.0)), "replan")) == "plan (replan) for vehicle 2: 2 waypoint(s) (1, 2) (3, 4)"
    assert event_line(MissionUploaded(2, 4, 0.31, 2, 0.25, 1)) == ("vehicle 2: mission v4 uploaded: ACCEPTED in 0.25 s, "
                                                                  "2 resend(s), attempt 1, 0.31 s after the tick")
    assert "given up" in event_line(UploadGaveUp(5, 1))
    assert event_line(Repositioned(2, 4)) is None  # dozens a flight: not a line each
