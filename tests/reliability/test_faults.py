"""Faults over real UDP: a vehicle process killed and restarted, a link that flaps.

The stub runs as its own process; the GCS is the real service in this one. A stub killed
with SIGKILL mid-mission and started again on the same ports is marked lost, then found
again. A link (a relay between the GCS and the vehicle) that drops everything for a few
seconds, again and again, is ridden out: the vehicle is lost and found each time and
still arrives. The zenoh side (a subscriber that disappears or stalls never slows the
control loop) is tested with the fan-out: tests/edge/test_zenoh_sink.py.
"""
from __future__ import annotations

import time
from pathlib import Path

import pytest

from gcs.bench.relay import LossyRelay
from gcs.app.config import config_for_scenario
from gcs.app.service import Service
from tests.reliability.helpers import StubProc, record, service, small_scenario, step_until, uploaded


def _kill_and_restart(tmp_path: Path, restarts: int) -> None:
    sc = small_scenario(n=1, target_x=800.0)  # 160 simulated s of flight: killed mid-mission at x10
    stub = StubProc(sc, tmp_path, 10.0)
    try:
        with service(sc, stub.base, heartbeat_timeout_s=0.8) as svc:
            assert step_until(svc, lambda: uploaded(svc, 1), 30.0), svc.uploader.counters
            for k in range(restarts):
                stub.kill()
                lost = step_until(svc, lambda: svc.swarm.vehicles[1].lost, 10.0)
                stub.start()
                found = step_until(svc, lambda: not svc.swarm.vehicles[1].lost, 30.0)
                record("restarts", fault=f"stub vehicle process SIGKILLed and restarted (#{k + 1})",
                       lost_then_found=lost and found)
                assert lost and found, (k, lost, found)
    finally:
        stub.stop()


def test_a_vehicle_process_killed_and_restarted_is_found_again(tmp_path: Path) -> None:
    _kill_and_restart(tmp_path, 1)


@pytest.mark.reliability
def test_a_vehicle_process_killed_and_restarted_three_times(tmp_path: Path) -> None:
    _kill_and_restart(tmp_path, 3)


def _flapping(tmp_path: Path, flaps: int, down_s: float, up_s: float, speed: float = 2.0,
              heartbeat_timeout_s: float = 1.5, target_x: float = 120.0) -> list[bool]:
    """``flaps`` times: the relay drops everything for ``down_s`` wall s, then passes all for
    ``up_s``; the stub at ``speed``. Every flap must be seen (lost), ridden out (found) and
    the flight, ``target_x`` m east at 5 m/s, must still arrive. Returns, per flap, whether the vehicle
    was still on its way when the link went down."""
    sc = small_scenario(n=1, target_x=target_x)
    stub = StubProc(sc, tmp_path, speed)
    relay = LossyRelay(("127.0.0.1", stub.base), 0.0, seed=3)
    cfg = config_for_scenario(sc, 0, endpoints=[{"url": f"udpout:127.0.0.1:{relay.port}"}],
                              zenoh={"enabled": False}, heartbeat_timeout_s=heartbeat_timeout_s)
    svc = Service(cfg, (), None)
    svc.open()
    seen_lost, en_route = 0, []
    try:
        assert step_until(svc, lambda: uploaded(svc, 1), 30.0), svc.uploader.counters
        for _ in range(flaps):
            en_route.append(1 not in svc.controller.arrived)
            relay.loss = 1.0  # everything dropped, both ways
            if step_until(svc, lambda: svc.swarm.vehicles[1].lost, down_s + 1.0):
                seen_lost += 1
            step_until(svc, lambda: False, max(0.0, down_s - heartbeat_timeout_s))
            relay.loss = 0.0
            assert step_until(svc, lambda: not svc.swarm.vehicles[1].lost, 10.0), "not found again after a flap"
            step_until(svc, lambda: False, up_s)
        arrived = step_until(svc, svc.finished, 90.0)
    finally:
        svc.close()
        relay.close()
        stub.stop()
    record("restarts", fault=f"link flapping: {flaps} x ({down_s:g} s down, {up_s:g} s up)",
           lost_then_found=f"{seen_lost}/{flaps}", arrived=arrived)
    assert seen_lost == flaps
    return en_route
    assert arrived, "the flight did not finish after the link came back"


def test_a_flapping_link_is_ridden_out(tmp_path: Path) -> None:
    # the stub at x8 (a quicker take-off): 240 m, 6 wall s of flight, span both flaps (~4.5 wall s)
    en_route = _flapping(tmp_path, 2, 1.3, 0.8, speed=8.0, heartbeat_timeout_s=0.8, target_x=240.0)
    assert all(en_route), "the vehicle had arrived before a flap: it rode nothing out"


@pytest.mark.reliability
def test_a_link_flapping_five_times_is_ridden_out(tmp_path: Path) -> None:
    _flapping(tmp_path, 5, 3.0, 2.0)
