"""Restarts survived, over real UDP with real processes (issue 6, Faults).

(a) ``antijam gcs`` flying the paper scenario is SIGKILLed once the first missions are on
board and the swarm is on its way, and started again: the new GCS reads the six missions
back, flies them on and re-plans round the jammer as usual; per the stub's truth every
vehicle finishes at the target, none jammed.
(b) A one-vehicle stub killed mid-mission and started again (on the ground, disarmed, no
mission, boot clock near 0) is found again, taken off again, given a fresh plan, and
arrives.
"""
from __future__ import annotations

import math
import re
import time
from pathlib import Path

import pytest

from models.world.scenario import Scenario
from tests.reliability.helpers import StubProc, record, service, small_scenario, step_until, uploaded
from tests.reliability.restart_helpers import GcsProc, all_done, gcs_config_file, min_x, outcome, read_truth, wait

SPEED = 5.0


def _gcs_restart(tmp_path: Path, sc: Scenario, speed: float, kill_at_x: float) -> None:
    stub = StubProc(sc, tmp_path, speed)
    cfg = gcs_config_file(sc, stub.base, tmp_path)
    first = second = None
    try:
        first = GcsProc(cfg, tmp_path / "gcs-1.log")
        assert first.wait_for("first plan for", 90.0), first.log()[-2000:]
        assert wait(lambda: min_x(read_truth(stub.truth)) >= kill_at_x, 60.0), read_truth(stub.truth)
        first.kill()
        killed = time.monotonic()
        x_killed = min_x(read_truth(stub.truth))
        second = GcsProc(cfg, tmp_path / "gcs-2.log")
        assert second.wait_for("flying them on", 60.0), second.log()[-3000:]
        down_s = time.monotonic() - killed
        done = wait(lambda: all_done(read_truth(stub.truth)), 120.0)
        truth = read_truth(stub.truth)
        log = second.log()
    finally:
        for g in (first, second):
            if g is not None:
                g.stop()
        stub.stop()
    assert truth is not None
    got = outcome(truth, (sc.target.x, sc.target.y), 3 * sc.swarm.spacing_m)
    m = re.search(r"downloaded (\d+) missions", log)
    downloaded = int(m.group(1)) if m else 0
    print(f"\nGCS killed at x>={x_killed:.0f} m, back flying after {down_s:.1f} s wall; {got}")
    print("\n".join(line for line in log.splitlines() if "found flying" in line or "downloaded" in line
                    or "first plan" in line or "scratch" in line))
    record("restarts", fault="GCS SIGKILLed and restarted mid-mission",
           detail=f"{sc.swarm.vehicles} vehicles, --speed {speed:g}, killed at x={x_killed:.0f} m, "
                  f"down {down_s:.1f} s wall", downloaded=f"{downloaded}/{sc.swarm.vehicles}", lost_then_found="-",
           arrived=f"{len(got['arrived'])}/{got['n']}", jammed=len(got["jammed"]),
           min_clearance_m=got["min_clearance_m"])
    assert "first plan for" not in log, "the restarted GCS planned from scratch over the missions"
    assert downloaded == sc.swarm.vehicles, log[-3000:]
    assert done, truth
    assert got["jammed"] == [], got
    assert len(got["arrived"]) == sc.swarm.vehicles, got


def paper_with_room(jammer_x: float = 330.0) -> Scenario:
    """The paper's swarm, jammer and target, the jammer and target ``jammer_x - 150`` m
    further out: at --speed 5 a GCS down for 5 s wall is 125 m of blind flight, more than
    the paper's 130 m from the start to the danger zone."""
    sc = Scenario()
    j = sc.jammers[0]
    return sc.model_copy(update={"jammers": [j.model_copy(update={"x": jammer_x})],
                                 "target": sc.target.model_copy(update={"x": sc.target.x + jammer_x - j.x}),
                                 "duration_s": 600.0})


@pytest.mark.reliability
def test_gcs_killed_and_restarted_mid_mission_flies_the_swarm_round_the_jammer(tmp_path: Path) -> None:
    _gcs_restart(tmp_path, paper_with_room(), SPEED, kill_at_x=15.0)


def _vehicle_restart(tmp_path: Path, target_x: float, speed: float, kill_after_s: float,
                     restarts: int = 1, kill_at_x: float | None = None,
                     heartbeat_timeout_s: float = 1.5) -> dict[str, object]:
    """One vehicle flying ``target_x`` m east: its stub killed after ``kill_after_s`` wall
    seconds of flight (or, given ``kill_at_x``, once the GCS sees it past that x, m) and
    started again, ``restarts`` times; returns the figures."""
    sc = small_scenario(n=1, target_x=target_x)
    stub = StubProc(sc, tmp_path, speed)
    logs: list[str] = []
    xs: list[int] = []

    def past(x: float) -> bool:
        fix = svc.swarm.vehicles[1].fix
        return fix is not None and fix.x >= x

    try:
        with service(sc, stub.base, heartbeat_timeout_s=heartbeat_timeout_s) as svc:
            svc.log = logs.append
            assert step_until(svc, lambda: uploaded(svc, 1), 30.0), svc.uploader.counters
            for k in range(1, restarts + 1):
                if kill_at_x is None:
                    step_until(svc, lambda: False, kill_after_s)
                else:
                    assert step_until(svc, lambda: past(kill_at_x), 30.0), logs
                xs.append(round(svc.swarm.vehicles[1].fix.x))  # type: ignore[union-attr]
                stub.kill()
                lost = step_until(svc, lambda: svc.swarm.vehicles[1].lost, 10.0)
                stub.start()
                replanned = step_until(svc, lambda: svc.restarts.get(1, 0) >= k and svc.uploader.active_version(1) > 0,
                                       60.0)
                assert lost and replanned, (k, lost, replanned, logs)
            arrived = step_until(svc, svc.finished, 90.0)
            step_until(svc, lambda: bool((read_truth(stub.truth) or {}).get("vehicles", {}).get("1", {}).get("mission_done")),
                       10.0)
            fix = svc.swarm.vehicles[1].fix
            goal = svc.controller.goals.get(1)
    finally:
        stub.stop()
    truth = read_truth(stub.truth) or {"vehicles": {}}
    v = truth["vehicles"].get("1", {})
    print(f"\nvehicle killed at x={xs} m; arrived={arrived}; "
          f"truth {({k: v.get(k) for k in ('x', 'y', 'mission_done', 'jammed', 'armed')})}")
    print("\n".join(line for line in logs if "restarted" in line or "fresh plan" in line or "found" in line))
    assert arrived, logs
    assert fix is not None and goal is not None and math.dist((fix.x, fix.y), goal) <= 3.0
    assert v.get("mission_done") and not v.get("jammed"), v
    return {"x_killed": xs}


def test_a_vehicle_restarted_mid_mission_takes_off_again_and_arrives(tmp_path: Path) -> None:
    # killed half way (the GCS saw it past x=40 m of 80), lost after 1 wall s of silence
    got = _vehicle_restart(tmp_path, 80.0, 20.0, 0.0, kill_at_x=40.0, heartbeat_timeout_s=1.0)
    record("restarts", fault="stub vehicle process SIGKILLed mid-mission and restarted",
           detail=f"1 vehicle, --speed 20, killed at x={got['x_killed']} m of 80", downloaded="-", lost_then_found=True,
           arrived="1/1 (took off again, fresh plan)", jammed=0)


@pytest.mark.reliability
def test_a_vehicle_restarted_three_times_mid_mission_still_arrives(tmp_path: Path) -> None:
    got = _vehicle_restart(tmp_path, 200.0, 5.0, 2.0, restarts=3)
    record("restarts", fault="stub vehicle process SIGKILLed mid-mission and restarted, 3 times",
           detail=f"1 vehicle, --speed 5, killed at x={got['x_killed']} m of 200", downloaded="-", lost_then_found="3/3",
           arrived="1/1 (took off again, fresh plan, each time)", jammed=0)
