"""The GCS service against the stub process over real UDP: avoidance off must lose a vehicle;
the paper swarm behaving as PX4, and a mixed one (three of each), reach the target."""
from __future__ import annotations

import re
from collections.abc import Callable
from pathlib import Path
from typing import Any

import pytest

from gcs.app.run import fly
from gcs.app.service import Service
from gcs.fleet.autopilot import ARDUCOPTER, PX4
from gcs.protocol.mission_types import DIALECT as M
from models.world.scenario import Scenario


def test_without_avoidance_the_paper_swarm_flies_into_the_jammer(tmp_path: Path) -> None:
    # straight at 5 m/s from take-off (~20 s) the swarm is at the jammer by ~50 s; the stub's
    # clock also runs while the GCS loads its estimator (up to ~3 wall s, 90 s at x30), so
    # give the flight 300 simulated seconds: it ends earlier, once every vehicle is done
    # (arrived, or lost: a jammed vehicle is silent, lost after 1 wall s here, not 3)
    res = fly(Scenario(duration_s=300), tmp_path, speed=30.0, avoidance=False, config={"heartbeat_timeout_s": 1.0})
    rep = res.report
    assert len(rep["jammed"]) >= 1, rep
    assert rep["min_clearance_m"] < 0
    # the jammed vehicles went silent and were reported lost, not counted as arrived
    assert not set(rep["jammed"]) & set(rep["reached"])


# ---- issue 16: PX4, and a mixed swarm told apart by their heartbeats ----------------------------

def _paper(autopilot: object) -> Scenario:
    return Scenario(duration_s=300).model_copy(update={"swarm": Scenario().swarm.model_copy(update={"autopilot": autopilot})})


def _regrouped_at_the_target(rep: dict) -> None:
    assert sorted(rep["reached"]) == [1, 2, 3, 4, 5, 6] and rep["jammed"] == [] and rep["regrouped"], rep
    # a caution (issue 19: the swarm slowed while loss rose near the jammer) is an alert that says
    # why, and its end another; so is the speed keeper telling a vehicle again that still crawls at the
    # caution's speed once it ended (a COMMAND_ACK names no speed: the superseded slow-down's ACK can be
    # taken for the new speed's, gcs.fleet.speed "Held to it"; seen in CI on the mixed swarm, "sysid 3:
    # flies 1.1 m/s, told 5.0 m/s: told again"); nothing else may be alerted
    corrected = re.compile(r"sysid \d+: flies [\d.]+ m/s, told [\d.]+ m/s: told again$")
    others = [a for a in rep["alerts"] if not a.startswith("caution") and not corrected.match(a)]
    assert rep["min_clearance_m"] > 0 and others == [], rep


def test_the_paper_swarm_behaving_as_px4_reaches_the_target(tmp_path: Path) -> None:
    res = fly(_paper("px4"), tmp_path, speed=15.0)
    _regrouped_at_the_target(res.report)


def _mode_commands(sent: dict[int, list[tuple[float, float, float]]]) -> Callable[[Any, list[tuple[int, Any]]], None]:
    """A wrapper of ``Service._send_all`` that notes every DO_SET_MODE's params 1-3 per vehicle."""
    original = Service._send_all

    def record(self: Any, out: list[tuple[int, Any]]) -> None:
        for sysid, msg in out:
            if msg.get_type() in ("COMMAND_LONG", "COMMAND_INT") and msg.command == M.MAV_CMD_DO_SET_MODE:
                sent.setdefault(sysid, []).append((msg.param1, msg.param2, msg.param3))
            assert msg.get_type() != "SET_MODE", "mode changes go as DO_SET_MODE"
        original(self, out)

    return record


def test_a_mixed_swarm_is_flown_as_one_each_vehicle_told_only_its_own_mode_numbers(
        tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    kinds = ["ardupilot", "px4"] * 3  # sysids 1, 3, 5 ArduCopter; 2, 4, 6 PX4
    sent: dict[int, list[tuple[float, float, float]]] = {}
    monkeypatch.setattr(Service, "_send_all", _mode_commands(sent))
    res = fly(_paper(kinds), tmp_path, speed=15.0)
    _regrouped_at_the_target(res.report)
    copter = {float(m) for m in (ARDUCOPTER.auto, ARDUCOPTER.guided, ARDUCOPTER.loiter)}
    px4 = {PX4.set_mode_params(m)[1:] for m in (PX4.auto, PX4.guided, PX4.loiter)}
    assert set(sent) == {1, 2, 3, 4, 5, 6}, sent  # every vehicle was told modes (take-off, AUTO)
    for sysid, params in sent.items():
        for p1, p2, p3 in params:
            assert int(p1) & M.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED
            if kinds[sysid - 1] == "ardupilot":  # ArduPilot reads param 2 alone: a PX4 (4, 3) is GUIDED
                assert p3 == 0.0 and p2 in copter, (sysid, params)
            else:  # PX4 reads main = param 2, sub = param 3: ArduCopter's GUIDED (4, 0) is AUTO.MISSION
                assert (p2, p3) in px4, (sysid, params)
