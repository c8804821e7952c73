"""RADIO_STATUS over real UDP reports what a SiK radio pair would measure (``sitl_stub.link``):
the vehicle-side noise rises towards a sinr jammer, by the field's powers; the scenario's
``radio.radio_status = false`` is a link with no such radio; a paper jammer's equivalent puts the
link's 50 % SINR on the paper's danger radius."""
from __future__ import annotations

import math

import numpy as np

from gcs.fleet.radio import sik_dbm
from models.world.field import make_field
from sitl_stub.link import radio_levels, sik_units
from tests.sitl_stub.helpers import Client, scenario, stub_running

# three vehicles abreast (y = -30, 0, 30: the line formation), a sinr jammer 100 m north
SINR = dict(swarm={"vehicles": 3, "formation": "line", "spacing_m": 30.0},
            jammers=[{"model": "sinr", "x": 0.0, "y": 100.0, "r50_m": 25.0, "shadow_sigma_db": 0.0}])


def test_the_vehicle_side_noise_rises_as_a_vehicle_nears_a_sinr_jammer() -> None:
    sc = scenario(**SINR)
    with stub_running(sc, speed=10.0) as stub:
        clients = [Client(p) for p in stub.ports]
        try:
            got = {}
            for i, c in enumerate(clients):
                assert c.connect(timeout=8.0) is not None
                msgs = [m for m in c.collect(8.0 / 10.0) if m.get_type() == "RADIO_STATUS"]  # 8 simulated s
                assert msgs, f"vehicle {i + 1} sent no RADIO_STATUS"
                got[i] = msgs
            truth = stub.truth()["vehicles"]
            where = [(truth[str(i + 1)]["x"], truth[str(i + 1)]["y"]) for i in range(3)]
        finally:
            for c in clients:
                c.close()
    law, link = make_field(sc), sc.link_budget()
    order = sorted(range(3), key=lambda i: -math.dist(where[i], (0.0, 100.0)))  # farthest first
    assert [round(math.dist(where[i], (0.0, 100.0))) for i in order] == [130, 100, 70]
    noise = [float(np.mean([sik_dbm(m.remnoise) for m in got[i]])) for i in order]
    assert noise[0] < noise[1] < noise[2], noise  # 130, 100, 70 m from the jammer
    for k, i in enumerate(order):  # each within the readings' noise of the field's own power
        true_rssi, true_noise, _, gcs_noise = radio_levels(law, link, where[i])
        assert abs(noise[k] - true_noise) < 1.5, (i, noise[k], true_noise)
        rssi = float(np.mean([sik_dbm(m.remrssi) for m in got[i]]))
        assert abs(rssi - true_rssi) < 2.0, (i, rssi, true_rssi)
        assert all(abs(sik_dbm(m.noise) - gcs_noise) < 4.0 for m in got[i])  # the GCS side: one place
    assert noise[2] - noise[0] > 5.0  # 10 n log10(130 / 70) = 6.7 dB at n 2.5, less the floor's share


def test_a_link_without_a_radio_sends_no_radio_status() -> None:
    sc = scenario(radio={"radio_status": False}, **SINR)
    with stub_running(sc, speed=10.0) as stub:
        c = Client(stub.ports[2])
        try:
            assert c.connect(timeout=8.0) is not None
            msgs = c.collect(4.0 / 10.0)
            assert len(msgs) > 50 and not [m for m in msgs if m.get_type() == "RADIO_STATUS"]
        finally:
            c.close()


def test_sik_units_round_trip_within_half_a_step() -> None:
    for dbm in (-120.0, -97.3, -64.0, -12.0):
        assert abs(sik_dbm(sik_units(dbm)) - dbm) <= 0.5 / 1.9 + 1e-9
    assert sik_units(-200.0) == 0 and sik_units(50.0) == 254 and sik_units(math.nan) == 255
    assert sik_dbm(255) is None and sik_dbm(-1) is None and sik_dbm(float("nan")) is None and sik_dbm("7") is None


def test_a_paper_jammers_equivalent_fails_the_link_on_its_danger_radius() -> None:
    sc = scenario(jammers=[{"x": 150.0, "y": 4.0, "A": 0.966}])
    law, link = make_field(sc), sc.link_budget()
    r_tau = law.discs()[0][2]
    _, noise_at_edge, _, _ = radio_levels(law, link, (150.0 - r_tau, 4.0))
    from models.world import sinr

    signal_at_jammer = float(sinr.gcs_dbm(np.array([150.0, 4.0]), link))
    assert abs(signal_at_jammer - noise_at_edge - link.mid_db) < 1e-6  # the link's 50 % SINR, on r_tau
    far, near = radio_levels(law, link, (0.0, 4.0))[1], radio_levels(law, link, (100.0, 4.0))[1]
    assert near - far > 10.0  # rises towards the jammer as a real one's would
