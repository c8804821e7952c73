"""Operator commands drive a flying swarm (issue 6, items 5 and 6), with real parts only.

The flight: ``python -m sitl_stub`` (three vehicles, free UDP ports, --speed 15) and the
daemon as ``antijam gcs`` (zenoh listening on a free loopback port, the swarm key from a
file). The test is the operator: ``gcs.edge.operator_channel.send_command`` over a zenoh session of its
own, and telemetry, plans and status read back from zenoh; ground truth from the stub's
truth file. One flight, told in order (each step starts where the last one left the
swarm, which is what an operator sees):

1. the configured target lies outside the geofence: no plan is sent, the reason is on
   ``antijam/<swarm>/status``, nothing is uploaded and nobody moves;
2. a target outside the fence is refused; one inside is flown to (reason "operator");
3. hold: every vehicle LOITERs and stops; a resume signed with another key changes
   nothing (still LOITER, still still, no new plan);
4. resume: AUTO, and they go on to their slots;
5. abort: everyone comes home.

The flight runs twice: vehicles that behave as ArduCopter, and as PX4 (issue 16: hold is
AUTO.LOITER, resume AUTO.MISSION; pymavlink names PX4's modes LOITER and MISSION).
"""
from __future__ import annotations

import json
import math
import os
import subprocess
import sys
import threading
import time
from collections.abc import Callable, Iterator
from pathlib import Path
from typing import Any

import pytest
import zenoh

from gcs.edge.fanout import open_session, session_config
from gcs.edge.operator_channel import send_command
from gcs.edge.operator_request import OperatorError
from gcs.app.run import free_port_block, start_stub, stop_process, stop_stub
from models.world.scenario import parse_scenario
from tests.edge.helpers import ROOT, free_endpoint

KEY_HEX = "5a" * 4 + "0123456789abcdef" * 3 + "c3" * 4
OTHER_KEY = bytes.fromhex("77" * 32)
SPEED = 15.0
N = 3
FENCE = {"min_x": -40.0, "max_x": 100.0, "min_y": -60.0, "max_y": 60.0, "max_alt_m": 120.0}
CONFIG_TARGET = (150.0, 0.0)  # outside FENCE: the first plan must not be sent
NEW_TARGET = (90.0, 25.0)  # about 19 s of flight at 5 m/s (1.3 s wall): time to hold on the way
SLOT_TOL_M = 2.5  # the stub's waypoint radius (2 m) plus the slot's acceptance


class Heard:
    """What the GCS publishes, as a subscriber sees it."""

    def __init__(self, session: zenoh.Session) -> None:
        self.lock = threading.Lock()
        self.telemetry: dict[int, dict[str, Any]] = {}
        self.plans: list[dict[str, Any]] = []
        self.statuses: list[dict[str, Any]] = []
        self._subs = [session.declare_subscriber("antijam/default/vehicle/*/telemetry", self._telemetry),
                      session.declare_subscriber("antijam/default/vehicle/*/plan", self._plan),
                      session.declare_subscriber("antijam/default/status", self._status)]

    def _telemetry(self, s: zenoh.Sample) -> None:
        doc = json.loads(s.payload.to_string())
        with self.lock:
            self.telemetry[doc["sysid"]] = doc

    def _plan(self, s: zenoh.Sample) -> None:
        with self.lock:
            self.plans.append(json.loads(s.payload.to_string()))

    def _status(self, s: zenoh.Sample) -> None:
        with self.lock:
            self.statuses.append(json.loads(s.payload.to_string()))

    def vehicles(self) -> dict[int, dict[str, Any]]:
        with self.lock:
            return dict(self.telemetry)

    def last_plans(self, reason: str) -> dict[int, dict[str, Any]]:
        with self.lock:
            return {p["sysid"]: p for p in self.plans if p["reason"] == reason}


class Flight:
    """The stub and ``antijam gcs`` as processes, and the operator's zenoh session."""

    def __init__(self, tmp: Path, autopilot: str = "ardupilot") -> None:
        self.auto_name = {"ardupilot": "AUTO", "px4": "MISSION"}[autopilot]  # what telemetry calls the mission mode
        sc = parse_scenario({"duration_s": 900.0, "swarm": {"vehicles": N, "formation": "line", "spacing_m": 10.0,
                                                            "autopilot": autopilot},
                             "target": {"x": CONFIG_TARGET[0], "y": CONFIG_TARGET[1]},
                             "jammers": [{"x": 0.0, "y": 400.0, "r_tau_m": 10.0}]}, "<operations>")
        self.tmp = tmp
        scenario = tmp / "scenario.json"
        scenario.write_text(sc.model_dump_json(), encoding="utf-8")
        self.truth_file = tmp / "truth.json"
        self.key_file = tmp / "swarm.key"
        self.key_file.write_text(KEY_HEX + "\n", encoding="ascii")
        self.key_file.chmod(0o600)
        self.log_file = tmp / "commands.jsonl"
        self.endpoint = free_endpoint()
        base = free_port_block(N)
        self.stub = start_stub(scenario, base, SPEED, self.truth_file)
        self.gcs_log = tmp / "gcs.log"
        self.gcs = subprocess.Popen([sys.executable, "-m", "gcs.cli", "gcs", "--config", str(self._config(tmp, base))],
                                    cwd=ROOT, stdin=subprocess.DEVNULL, stdout=self.gcs_log.open("w"),
                                    stderr=subprocess.STDOUT, env=dict(os.environ, PYTHONUNBUFFERED="1"))
        self.session = open_session(session_config(None, connect=self.endpoint), "test operator")
        self.heard = Heard(self.session)

    def _config(self, tmp: Path, base: int) -> Path:
        endpoints = "\n".join(f'[[endpoints]]\nurl = "udpout:127.0.0.1:{base + i}"' for i in range(N))
        fence = ", ".join(f"{k} = {v}" for k, v in FENCE.items())
        text = f"""vehicles = {N}
formation = "line"
telemetry_hz = 5.0
signing_key_file = "{self.key_file}"
target = {{ x = {CONFIG_TARGET[0]}, y = {CONFIG_TARGET[1]} }}
geofence = {{ {fence} }}
{endpoints}
[zenoh]
listen = ["{self.endpoint}"]
[operator]
log_file = "{self.log_file}"
"""
        path = tmp / "gcs.toml"
        path.write_text(text, encoding="utf-8")
        return path

    def command(self, command: str, key: bytes | None = None, **args: float) -> dict[str, Any]:
        return send_command(self.session, "default", command, args, key or bytes.fromhex(KEY_HEX), "tester", 10.0)

    def truth(self) -> dict[str, Any]:
        try:
            return json.loads(self.truth_file.read_text(encoding="utf-8"))["vehicles"]
        except (OSError, ValueError, KeyError):
            return {}

    def wait(self, what: str, cond: Callable[[], bool], timeout_s: float) -> None:
        deadline = time.monotonic() + timeout_s
        while time.monotonic() < deadline:
            assert self.gcs.poll() is None, f"antijam gcs exited: {self.log()}"
            assert self.stub.poll() is None, "the stub exited"
            if cond():
                return
            time.sleep(0.1)
        pytest.fail(f"timed out waiting for {what}; truth {self.truth()}; gcs log: {self.log()}")

    def log(self) -> str:
        return self.gcs_log.read_text(errors="replace")[-3000:]

    def close(self) -> None:
        self.session.close()
        stop_process(self.gcs, 10.0)
        stop_stub(self.stub)


@pytest.fixture(params=["ardupilot", "px4"])
def flight(tmp_path: Path, request: pytest.FixtureRequest) -> Iterator[Flight]:
    f = Flight(tmp_path, request.param)
    try:
        yield f
    finally:
        f.close()


def _modes(f: Flight) -> set[str]:
    return {v["mode"] for v in f.heard.vehicles().values()}


def _xy(f: Flight) -> dict[int, tuple[float, float]]:
    return {s: (v["x"], v["y"]) for s, v in f.heard.vehicles().items()}


def _at(f: Flight, goals: dict[int, tuple[float, float]]) -> bool:
    truth = f.truth()
    return len(goals) == N and all(
        str(s) in truth and math.dist((truth[str(s)]["x"], truth[str(s)]["y"]), g) <= SLOT_TOL_M for s, g in goals.items())


def _centre(points: list[tuple[float, float]]) -> tuple[float, float]:
    return (sum(p[0] for p in points) / len(points), sum(p[1] for p in points) / len(points))


def _ends(plans: dict[int, dict[str, Any]]) -> dict[int, tuple[float, float]]:
    return {s: tuple(p["waypoints"][-1]) for s, p in plans.items()}  # type: ignore[misc]


def test_operator_commands_drive_the_flying_swarm(flight: Flight) -> None:
    f = flight
    # 1. the configured target is outside the fence: refused plans, reasons on the status key
    def refused_on_status() -> bool:
        with f.heard.lock:
            alerts = [a for st in f.heard.statuses for a in st["alerts"]]
        return sum("not sent" in a and "outside the geofence" in a for a in alerts) >= N
    f.wait("the refused plans' reasons on the status key", refused_on_status, 40.0)
    with f.heard.lock:
        assert not f.heard.plans, "a plan that failed the safety checks was sent"
        assert f.heard.statuses[-1]["uploads"]["done"] == 0
    assert all(math.dist((v["x"], v["y"]), (v["track"][0][1], v["track"][0][2])) < 1.0 for v in f.truth().values())

    # 2. set-target: outside the fence refused, inside flown to with reason "operator"
    reply = f.command("set-target", x=200.0, y=0.0)
    assert not reply["accepted"] and "outside the geofence" in reply["reason"], reply
    reply = f.command("set-target", x=NEW_TARGET[0], y=NEW_TARGET[1])
    assert reply["accepted"], reply
    f.wait("an operator plan for every vehicle", lambda: len(f.heard.last_plans("operator")) == N, 20.0)
    goals = _ends(f.heard.last_plans("operator"))
    assert math.dist(_centre(list(goals.values())), NEW_TARGET) < 1.0, goals
    f.wait("all in AUTO and on their way", lambda: _modes(f) == {f.auto_name} and all(x > 15.0 for x, _ in _xy(f).values()), 20.0)

    # 3. hold: LOITER, and they stop; a resume signed with another key changes nothing
    assert f.command("hold")["accepted"]
    f.wait("every vehicle in LOITER", lambda: _modes(f) == {"LOITER"}, 10.0)
    time.sleep(3.0 / SPEED)  # settle: 3 s of flight
    still = _xy(f)
    before = {s: p["t"] for s, p in f.heard.last_plans("operator").items()}
    with pytest.raises(OperatorError, match="no reply signed with this key"):  # refused, and the reply,
        f.command("resume", key=OTHER_KEY)  # signed with the swarm's key, is no answer to this sender (issue 13)
    time.sleep(10.0 / SPEED)  # 10 s of flight: held, the vehicles must not have moved
    moved = {s: math.dist(p, still[s]) for s, p in _xy(f).items()}
    assert max(moved.values()) < 1.0, moved
    assert _modes(f) == {"LOITER"}
    assert {s: p["t"] for s, p in f.heard.last_plans("operator").items()} == before
    assert not _at(f, goals)
    assert f.command("hold")["reason"] == "hold: already held"

    # 4. resume: AUTO, and they arrive
    reply = f.command("resume")
    assert reply["accepted"], reply
    assert f.command("resume")["reason"] == "resume: not held"
    f.wait("the vehicles at their operator slots", lambda: _at(f, goals), 30.0)

    # 5. abort: everyone home, through the same planner, reason "abort"
    reply = f.command("abort")
    assert reply["accepted"], reply
    f.wait("an abort plan for every vehicle", lambda: len(f.heard.last_plans("abort")) == N, 20.0)
    home = _ends(f.heard.last_plans("abort"))
    assert math.dist(_centre(list(home.values())), (0.0, 0.0)) < 1.0, home
    f.wait("the vehicles home", lambda: _at(f, home), 30.0)

    # every command was logged, with its outcome and never the key or the mac
    entries = [json.loads(line) for line in f.log_file.read_text(encoding="utf-8").splitlines()]
    assert [(e["command"], e["accepted"]) for e in entries] == [
        ("set-target", False), ("set-target", True), ("hold", True), ("resume", False), ("hold", False),
        ("resume", True), ("resume", False), ("abort", True)]
    assert not any("mac" in e for e in entries) and KEY_HEX not in f.log_file.read_text()


# ---- in process: the mode commands' ACKs (the station feeds them to the mode keeper), and a hold kept against a late AUTO

def test_mode_commands_end_on_their_acks_and_a_hold_outlasts_a_late_auto(tmp_path: Path) -> None:
    from gcs.app.assembly import make_station, operations_for
    from gcs.app.config import config_for_scenario
    from gcs.app.service import Service
    from gcs.edge.operator_channel import OperatorCommand
    from gcs.fleet.autopilot import ARDUCOPTER
    from tests.reliability.helpers import small_scenario, step_until, stub_process, uploaded

    sc = small_scenario(n=2, target_x=400.0)
    with stub_process(sc, tmp_path, speed=10.0) as stub:
        cfg = config_for_scenario(sc, stub.base, zenoh={"enabled": False})
        station = make_station(cfg)
        ops = operations_for(station, cfg)
        svc = Service(cfg, station=station, operator=ops)
        keeper = station.modes
        COPTER_AUTO, COPTER_LOITER = ARDUCOPTER.auto, ARDUCOPTER.loiter
        svc.open()
        try:
            assert step_until(svc, lambda: uploaded(svc, 2), 30.0), svc.uploader.counters
            ok, reason = ops.apply(OperatorCommand("hold", "t", "n1", 0.0))
            assert ok, reason
            modes = lambda m: all(v.custom_mode == m for v in svc.swarm.vehicles.values())  # noqa: E731
            assert step_until(svc, lambda: modes(COPTER_LOITER) and not keeper.commands, 10.0)
            assert keeper.counters["mode_acked"] == 2, keeper.counters  # ended by the ACKs, not by the heartbeat
            assert svc.uploader.resume_auto(1, time.monotonic()) == []  # the GCS itself sends no AUTO while held
            # an AUTO from elsewhere meanwhile (another ground station, a script)
            from gcs.protocol.mission_types import DIALECT as M
            svc._send_all([(1, M.MAVLink_command_long_message(1, 1, M.MAV_CMD_DO_SET_MODE, 0,
                                                              M.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED, COPTER_AUTO,
                                                              0, 0, 0, 0, 0))])
            assert step_until(svc, lambda: svc.swarm.vehicles[1].custom_mode == COPTER_AUTO, 10.0)
            assert step_until(svc, lambda: modes(COPTER_LOITER), 10.0)
            assert keeper.counters["mode_reasserted"] >= 1
            ok, reason = ops.apply(OperatorCommand("resume", "t", "n2", 0.0))
            assert ok, reason
            assert step_until(svc, lambda: modes(COPTER_AUTO) and not keeper.commands, 10.0)
            assert keeper.counters["mode_failed"] == 0 and not keeper.failures
        finally:
            svc.close()


# ---- replies without a flight ---------------------------------------------------------------

def _idle_station(**overrides: Any) -> Any:
    """A station that has heard no vehicle, and its config."""
    from gcs.app.assembly import make_station
    from gcs.app.config import parse_config

    cfg = parse_config({"endpoints": [{"url": "udpout:127.0.0.1:9"}], **overrides}, env={})
    return make_station(cfg), cfg


def test_replies_name_why_a_command_cannot_apply_now() -> None:
    from gcs.app.assembly import operations_for
    from gcs.edge.operator_channel import OperatorCommand

    svc, cfg = _idle_station(geofence=FENCE)
    ops = operations_for(svc, cfg)
    cmd = lambda c, target=None: ops.apply(OperatorCommand(c, "t", "nonce-1", 0.0, target))  # noqa: E731
    assert cmd("hold") == (False, "hold: the swarm has no mission yet")
    assert cmd("resume") == (False, "resume: not held")
    assert cmd("set-target", (500.0, 0.0)) == (False, "set-target: (500.0, 0.0) is outside the geofence")
    assert svc.controller.target == (300.0, 0.0)  # refused: unchanged
    ok, reason = cmd("set-target", (50.0, 20.0))
    assert ok and "(50.0, 20.0)" in reason and svc.controller.target == (50.0, 20.0)
    ok, reason = cmd("abort")
    assert ok and svc.controller.target == (0.0, 0.0)
    assert ops.poll(0.0) == [] and not svc.modes.commands  # no vehicle heard: no mode command made or sent


def test_operator_commands_can_be_switched_off() -> None:
    from gcs.app.assembly import operations_for
    from gcs.app.orders import attach_operator

    station, cfg = _idle_station(operator={"enabled": False})
    assert attach_operator(operations_for(station, cfg), None, cfg, print) is None
