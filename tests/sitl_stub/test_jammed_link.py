"""The jammed link over real UDP: loss is what the model says, and a jammed vehicle is stuck and silent.

Downlink loss is read from MAVLink sequence numbers (every frame the vehicle sends
takes one, lost or not), uplink loss from RADIO_STATUS.rxerrors against what the
client sent. Bounds are binomial, at about four standard deviations.
"""
from __future__ import annotations

import math
import time

import pytest

from models.world.jamming import Jammer, disruption
from tests.sitl_stub.helpers import M, Client, home_of, scenario, stub_running, take_off

SPEED = 20.0  # simulated seconds per wall second; the waits below are sized in simulated time
# the stuck-vehicle test arms and takes off through a ~12%-lossy link: at x20 a lost take-off
# command's resend (1 wall s later) came after the copter's auto-disarm on the ground
STUCK_SPEED = 10.0


def _sent_and_received(msgs: list) -> tuple[int, int]:
    """(frames the vehicle sent between the first and last received, frames received), from seq."""
    seqs = [m.get_seq() for m in msgs]
    span = sum((b - a) % 256 for a, b in zip(seqs, seqs[1:]))
    return span + 1, len(seqs)


def _within(k: int, n: int, p: float, sigmas: float = 4.0) -> bool:
    return abs(k - n * p) <= sigmas * math.sqrt(n * p * (1 - p)) + 1


@pytest.mark.parametrize("p_true", [0.3, 0.45])
def test_packet_loss_in_both_directions_is_the_true_disruption(p_true: float) -> None:
    d = 30.0
    A = p_true ** (1.0 / d)  # P = A**r with k = 1: the vehicle, on the ground at (0, 0), sees p_true
    sc = scenario(swarm={"vehicles": 1}, jammers=[{"x": d, "y": 0.0, "A": A}])
    assert abs(float(disruption([[0.0, 0.0]], [Jammer(d, 0.0, A)])[0]) - p_true) < 1e-9
    with stub_running(sc, speed=SPEED) as stub:
        c = Client(stub.ports[0])
        try:
            assert c.connect(timeout=8.0) is not None
            msgs = c.collect(20.0 / SPEED)  # 20 simulated s of telemetry
            n, k = _sent_and_received(msgs)
            assert n > 400 and _within(k, n, 1.0 - p_true), (k, n)
            jam_p = [m.value for m in msgs if m.get_type() == "NAMED_VALUE_FLOAT" and m.name == "JAM_P"]
            assert len(jam_p) > 10 and abs(sum(jam_p) / len(jam_p) - p_true) < 0.04
            for _ in range(300):  # the uplink: a burst of heartbeats
                c.heartbeat()
            sent = c.mav.total_packets_sent
            time.sleep(0.3)
            c.collect(2.0 / SPEED)
            radio = c.wait("RADIO_STATUS")
            assert radio is not None and _within(radio.rxerrors, sent, p_true, 4.5), (radio.rxerrors, sent)
            assert stub.truth()["vehicles"]["1"]["jammed"] is False
        finally:
            c.close()


def test_a_vehicle_that_enters_the_danger_radius_is_stuck_and_silent() -> None:
    sc = scenario(swarm={"vehicles": 2, "formation": "line", "spacing_m": 10.0},
                  jammers=[{"x": 60.0, "y": -5.0, "r_tau_m": 20.0}])
    with stub_running(sc, speed=STUCK_SPEED) as stub:
        c1, c2 = Client(stub.ports[0]), Client(stub.ports[1])
        try:
            assert c1.connect() is not None and c2.connect() is not None
            take_off(c1, 1, alt_m=10.0)
            assert c1.wait("GLOBAL_POSITION_INT", 5.0, cond=lambda m: m.relative_alt > 9_500) is not None
            lat, lon = home_of(sc).to_global(100.0, -5.0)
            # resent if lost: the link already loses ~12% each way here (a round trip ~23%), and the
            # vehicle flies into the danger disc 8 simulated s (0.8 wall s) after the first try, so
            # resend often: a 2 s timeout lost the test whenever the first ACK was lost (2 in 10)
            ack = c1.command(1, M.MAV_CMD_DO_REPOSITION, -1, 0, 0, 0, lat, lon, 10.0, timeout=0.12, tries=25)
            assert ack is not None and ack.result == M.MAV_RESULT_ACCEPTED, (ack, stub.truth()["vehicles"]["1"], c1.counts)
            last = None
            end = time.monotonic() + 60.0 / STUCK_SPEED
            while time.monotonic() < end:  # until 5 simulated s (50 positions at 10 Hz) pass in silence
                m = c1.recv(5.0 / STUCK_SPEED)
                if m is None and last is not None:
                    break
                if m is not None and m.get_type() == "LOCAL_POSITION_NED":
                    last = m
            truth = stub.truth()["vehicles"]["1"]
            assert truth["jammed"] and truth["jammed_at_s"] is not None
            assert 40.0 <= truth["x"] < 40.5 and abs(truth["y"] + 5.0) < 0.1  # at the danger disc's edge
            assert last is not None and 35.0 < last.y <= truth["x"] + 0.01  # heard until shortly before
            assert truth["min_clearance_m"] < 0.0
            for _ in range(5):
                c1.mav.command_long_send(1, 1, M.MAV_CMD_NAV_RETURN_TO_LAUNCH, 0, 0, 0, 0, 0, 0, 0, 0)
            assert c1.collect(5.0 / STUCK_SPEED) == []  # silent for good, deaf too
            after = stub.truth()["vehicles"]["1"]
            assert (after["x"], after["y"], after["alt_m"]) == (truth["x"], truth["y"], truth["alt_m"])
            assert c2.wait("HEARTBEAT", 2.0) is not None  # the other vehicle flies on
            assert stub.truth()["vehicles"]["2"]["jammed"] is False
        finally:
            c1.close()
            c2.close()
