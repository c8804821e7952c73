"""The closed loop (``gcs.cli.closedloop``, ``antijam margins --closed-loop``) flies what the
caution orders, as the real flight does: its links lose frames with the vehicles' true P, the
service's loss windows count them, and the swarm slows while the loss rises unexplained."""
from __future__ import annotations

from gcs.cli import closedloop
from gcs.cli.sweep import scenario_for
from sitl_stub.telemetry import STREAMS


def test_the_closed_loop_slows_the_swarm_when_the_caution_says_and_not_without_it():
    sc = scenario_for(1, 15)  # sweep seed 1, scenario 1015: a 31 m jammer the caution slows the swarm beside
    slowed = closedloop.fly(sc, caution=True)
    cruise = closedloop.fly(sc, caution=False)
    assert slowed["ok"] and cruise["ok"]
    assert slowed["slowed_s"] >= 10.0  # vehicle seconds with some vehicle below the cruise
    assert cruise["slowed_s"] == 0.0
    assert slowed["time_s"] > cruise["time_s"] + 10.0  # the crawl costs time, as in the real sweep


def test_the_closed_loops_frame_rate_is_the_stubs_telemetry():
    """``gcs`` never imports the stub, so the closed loop states the rate its links lose frames at:
    it must be what the stub's vehicles send."""
    assert closedloop.FRAMES_HZ == sum(s.hz for s in STREAMS)
