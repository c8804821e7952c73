"""The stub in a world that is not the paper's (issue 19): loss from the SINR field, a vehicle
jammed where that loss passes P_tau, the truth file's contour distances, and vehicles that
send only what a real autopilot sends (radio.report_jam_p = false), over real UDP."""
from __future__ import annotations

import math
import time

import numpy as np

from models.world import sinr
from models.world.field import SinrField, make_field
from models.world.sinr import LinkBudget, SinrJammer
from sitl_stub.truth import TruthRecorder
from sitl_stub.world import World
from tests.sitl_stub.helpers import M, Client, scenario, stub_running

LINK = LinkBudget()


def test_a_vehicle_is_jammed_where_the_sinr_loss_passes_p_tau() -> None:
    jam = SinrJammer(150.0, 4.0, sinr.tx_for_r50(25.0, (150.0, 4.0), LINK), 3.0, 30.0)
    law = SinrField([jam], LINK, 0.5, seed=5)
    w = World(np.array([[40.0, 10.0], [40.0, 120.0]]), law, 0.5, speed_mps=10.0)
    rec = TruthRecorder(w, law, 0.5, 20.0)
    w.powered[:] = True
    w.alt[:] = 20.0
    w.set_goal(0, 260.0, 10.0, 20.0)  # straight through the zone
    w.set_goal(1, 260.0, 120.0, 20.0)  # far past it
    t, dt, before, rates = 0.0, 0.05, 0.0, []
    for _ in range(600):
        t += dt
        p_prev = float(w.p_true[0])
        ev = w.step(dt, t)
        rec.observe(w, t)
        rates.append(float(w.p_rate()[0]))
        if 0 in ev.jammed:
            before = p_prev
            break
    assert w.jammed[0] and not w.jammed[1]
    assert w.p_true[0] > 0.5 >= before  # jammed on the step the true loss passed P_tau
    assert max(rates) > 0.05  # the loss was climbing as it flew in (dP/dt from the field)
    doc = rec.document(w, [_Ap(), _Ap()], t)
    v1, v2 = doc["vehicles"]["1"], doc["vehicles"]["2"]
    assert -1.0 < v1["min_clearance_m"] <= 0.0 and -1.0 < v1["min_contour_distance_m"] <= 0.0
    assert v2["min_contour_distance_m"] > 50.0 and v2["jammed"] is False
    (zone,) = doc["jammers"]
    assert zone["model"] == "sinr" and zone["r50_nominal_m"] == 25.0
    assert zone["r_tau_min_m"] < zone["r_tau_m"] and doc["discs"] == [[150.0, 4.0, zone["r_tau_m"]]]
    assert math.dist((v1["x"], v1["y"]), (150.0, 4.0)) <= zone["r_tau_m"]


class _Ap:
    """What the truth document reads of an autopilot."""

    mission_done, mode, armed = False, 4, True


FAR_GCS = LinkBudget(gcs_x=-200.0)  # the GCS antenna 200 m west of the vehicle's launch point


def _tx_for_loss_at_home(p: float, d: float) -> float:
    """The power of a jammer ``d`` m east of home that makes the loss ``p`` at home (bisection)."""
    lo, hi = -80.0, 60.0
    for _ in range(60):
        mid = 0.5 * (lo + hi)
        loss = SinrField([SinrJammer(d, 0.0, mid, 0.0, 30.0)], FAR_GCS, 0.5).loss(np.zeros(2))
        lo, hi = (lo, mid) if loss > p else (mid, hi)
    return 0.5 * (lo + hi)


def test_without_jam_p_the_link_loses_what_the_sinr_world_says_and_sends_no_jam_p() -> None:
    p_true, d = 0.3, 30.0
    tx = _tx_for_loss_at_home(p_true, d)
    sc = scenario(swarm={"vehicles": 1}, radio={"report_jam_p": False}, world={"link": {"gcs_x": -200.0}},
                  jammers=[{"model": "sinr", "x": d, "y": 0.0, "tx_dbm": tx, "shadow_sigma_db": 0.0}])
    assert abs(float(make_field(sc).loss(np.zeros(2))) - p_true) < 1e-6
    with stub_running(sc, speed=20.0) as stub:
        c = Client(stub.ports[0])
        try:
            assert c.connect(timeout=8.0) is not None
            # ~20 simulated s: until the vehicle has sent 300 frames (its sequence numbers count the lost
            # ones), not for a fixed wall time: a stub in this process stalled by the rest of the suite
            # (one run: 114 sent in 1 s of wall time, 560 expected) sends fewer, not lossier
            msgs: list = []
            end, sent = time.monotonic() + 15.0, 0
            while time.monotonic() < end and sent <= 300:
                msgs += c.collect(0.25)
                seqs = [m.get_seq() for m in msgs]
                sent = sum((b - a) % 256 for a, b in zip(seqs, seqs[1:])) + 1
            assert sent > 300 and abs(len(seqs) / sent - (1 - p_true)) < 4 * math.sqrt(p_true * (1 - p_true) / sent) + 0.01
            assert not [m for m in msgs if m.get_type() == "NAMED_VALUE_FLOAT"]  # a real autopilot sends none
            ack = c.command(1, M.MAV_CMD_REQUEST_MESSAGE, M.MAVLINK_MSG_ID_NAMED_VALUE_FLOAT, 0, 0, 0, 0, 0, 0, tries=10)
            assert ack is not None and ack.result == M.MAV_RESULT_UNSUPPORTED
            ack = c.command(1, M.MAV_CMD_SET_MESSAGE_INTERVAL, M.MAVLINK_MSG_ID_NAMED_VALUE_FLOAT, 100_000, 0, 0, 0, 0, 0,
                            tries=10)
            assert ack is not None and ack.result == M.MAV_RESULT_UNSUPPORTED
            assert not [m for m in c.collect(0.5) if m.get_type() == "NAMED_VALUE_FLOAT"]
            truth = stub.truth()
            assert truth["jammers"][0]["model"] == "sinr"
            v = truth["vehicles"]["1"]
            assert abs(v["p"] - p_true) < 1e-6 and v["contour_distance_m"] > 0.0  # 30 % loss: outside the 50 % contour
        finally:
            c.close()
