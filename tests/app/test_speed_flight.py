"""Issue 19 item 4 against the real stub over UDP: the GCS tells the vehicles its cruise
(DO_CHANGE_SPEED) and they fly it; a vehicle that flies its own faster cruise (the GCS told
not to command it: ``command_speed = false``) is measured, alerted, and planned with at the
speed it flies. The speed each vehicle really flew is read from the stub's truth track (one
point a simulated second); what the GCS decided, from the flight's ``gcs.log``."""
from __future__ import annotations

import json
import math
import re
from pathlib import Path
from typing import Any

import pytest

from gcs.app.run import fly
from models.world.scenario import Scenario

OWN_CRUISE_MPS = 8.0  # the vehicles' own default cruise (ArduCopter's WPNAV_SPEED in the stub)
PLANNED_MPS = 5.0  # the GCS's planned cruise (config default)


def _scenario() -> Scenario:
    return Scenario.model_validate({
        "duration_s": 60.0, "swarm": {"vehicles": 2, "speed_mps": OWN_CRUISE_MPS, "spacing_m": 10.0},
        "jammers": [{"x": 500.0, "y": 400.0, "r_tau_m": 10.0}], "target": {"x": 130.0, "y": 0.0}})


def _cruise_flown(truth: dict[str, Any]) -> list[float]:
    """Per vehicle, the median ground speed over its track's seconds of horizontal flight (m/s)."""
    out = []
    for v in truth["vehicles"].values():
        tr = v["track"]
        speeds = sorted(math.dist(a[1:], b[1:]) / (b[0] - a[0]) for a, b in zip(tr, tr[1:]) if b[0] > a[0])
        moving = [s for s in speeds if s > 1.0]
        out.append(moving[len(moving) // 2])
    return out


def _flight(tmp_path: Path, config: dict[str, Any] | None) -> tuple[dict[str, Any], list[float], str]:
    res = fly(_scenario(), tmp_path, speed=10.0, config=config)
    truth = json.loads((tmp_path / "truth.json").read_text())
    return res.report, _cruise_flown(truth), (tmp_path / "gcs.log").read_text()


def test_a_commanded_vehicle_flies_the_commanded_speed(tmp_path: Path) -> None:
    report, flown, log = _flight(tmp_path, None)
    assert sorted(report["reached"]) == [1, 2]
    assert all(abs(s - PLANNED_MPS) <= 0.5 for s in flown), flown
    assert re.search(r"vehicle 1: DO_CHANGE_SPEED 5\.0 m/s ACCEPTED \(entered AUTO", log)
    assert re.search(r"vehicle 2: mission v1 uploaded: ACCEPTED in [0-9.]+ s, \d+ resend\(s\), attempt 1", log)
    assert "flies" not in log  # never measured too fast


def test_a_vehicle_left_at_its_own_cruise_is_planned_at_its_measured_speed(tmp_path: Path) -> None:
    report, flown, log = _flight(tmp_path, {"command_speed": False})
    assert sorted(report["reached"]) == [1, 2]
    assert all(abs(s - OWN_CRUISE_MPS) <= 0.8 for s in flown), flown
    assert "DO_CHANGE_SPEED" not in log
    fast = re.search(r"alert: sysid \d: flies ([0-9.]+) m/s, told 5\.0 m/s: speed commands are off", log)
    assert fast and abs(float(fast.group(1)) - OWN_CRUISE_MPS) <= 0.5, log
    plans = [(float(m.group(1)), float(m.group(2)), float(m.group(3)))
             for m in re.finditer(r"planning with ([0-9.]+) m/s .*reaction distance ([0-9.]+) m over a ([0-9.]+) s cycle", log)]
    speed, reach, cycle = plans[-1]
    assert abs(speed - OWN_CRUISE_MPS) <= 0.5 and reach == pytest.approx(speed * cycle, abs=0.2)
