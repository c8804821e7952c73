"""A second standard ground-station library against the stub: MAVSDK (the native binding,
``mavsdk`` >= 4 on PyPI, the C++ library PX4's and QGC's tooling build on).

MAVSDK runs in its own process (its C++ threads and log lines stay out of pytest), as a
ground station on ``udpout://127.0.0.1:PORT``: it must discover the autopilot by its
heartbeats, read its position, upload a mission with the MAVLink mission protocol
(``MissionRaw``), download it back item for item, then arm and take off (``Action``).
"""
from __future__ import annotations

import json
import subprocess
import sys

import pytest

from tests.sitl_stub.helpers import home_of, scenario, stub_running

pytest.importorskip("mavsdk")

# Both clients' start: connect as a ground station, find the autopilot, wait for its position.
PREAMBLE = r"""
import json, math, sys, time
from mavsdk import ComponentType, Configuration, Mavsdk
from mavsdk.plugins.action import Action
from mavsdk.plugins.telemetry import Telemetry

port, lat, lon = int(sys.argv[1]), float(sys.argv[2]), float(sys.argv[3])
out = {}
m = Mavsdk(Configuration.create_with_component_type(ComponentType.GROUND_STATION))
m.add_any_connection(f"udpout://127.0.0.1:{port}")
s = m.first_autopilot(15.0)
t = Telemetry(s)
deadline = time.monotonic() + 10.0
while time.monotonic() < deadline and not (math.isfinite(t.position().latitude_deg) and t.position().latitude_deg != 0):
    time.sleep(0.1)
"""

CLIENT = PREAMBLE + r"""
from mavsdk.plugins.mission_raw import MissionItem, MissionRaw
out["sysid"] = s.get_system_id() if s is not None else None
pos = t.position()
out["lat"], out["lon"] = pos.latitude_deg, pos.longitude_deg
items = [MissionItem(seq=i, frame=6, command=16, current=1 if i == 0 else 0, autocontinue=1,
                     x=int(round((lat + 1e-4 * i) * 1e7)), y=int(round((lon + 2e-4 * i) * 1e7)), z=20.0 + i)
         for i in range(4)]
mr = MissionRaw(s)
mr.upload_mission(items)
back = mr.download_mission()
out["sent"] = [[i.seq, i.command, i.x, i.y, i.z] for i in items]
out["back"] = [[b.seq, b.command, b.x, b.y, b.z] for b in back]
a = Action(s)
a.set_takeoff_altitude(15.0)
a.arm()
a.takeoff()
deadline = time.monotonic() + 20.0
while time.monotonic() < deadline and not t.position().relative_altitude_m >= 10.0:
    time.sleep(0.1)
out["armed"], out["rel_alt_m"] = t.armed(), t.position().relative_altitude_m
print("RESULT " + json.dumps(out), flush=True)
"""


def test_mavsdk_discovers_the_stub_round_trips_a_mission_and_takes_off() -> None:
    sc = scenario(swarm={"vehicles": 1})
    home = home_of(sc)
    with stub_running(sc, speed=2.0) as stub:
        r = _run_client(CLIENT, stub.ports[0], home.lat, home.lon, timeout_s=60.0)
    assert r["sysid"] == 1
    assert abs(r["lat"] - home.lat) < 1e-3 and abs(r["lon"] - home.lon) < 1e-3, r
    assert r["back"] == r["sent"], r
    assert r["armed"] and r["rel_alt_m"] >= 10.0, r


# ---- issue 16: PX4's own SDK flies the PX4 stub; the GCS uploads to a vehicle side it did not write

PX4_CLIENT = PREAMBLE + r"""
from mavsdk.plugins.mission import Mission, MissionItem, MissionPlan

out["amsl_m"] = t.position().absolute_altitude_m
# speed NaN: a finite one would add DO_CHANGE_SPEED items (frame MISSION, z NaN) to the mission
items = [MissionItem(lat + 1e-4 * i, lon + 1e-4 * i, 10.0, math.nan, True, math.nan, math.nan,
                     MissionItem.CameraAction.NONE, math.nan, math.nan, 1.0, math.nan, math.nan,
                     MissionItem.VehicleAction.NONE) for i in range(1, 4)]
mission = Mission(s)
mission.upload_mission(MissionPlan(items))
a = Action(s)
a.arm()
a.takeoff()  # PX4: NAV_TAKEOFF with NaN params, climbs to MIS_TAKEOFF_ALT
deadline = time.monotonic() + 20.0
while time.monotonic() < deadline and t.position().relative_altitude_m < 2.0:
    time.sleep(0.1)
out["takeoff_alt_m"] = t.position().relative_altitude_m
mission.start_mission()
deadline = time.monotonic() + 30.0
while time.monotonic() < deadline and not mission.is_mission_finished():
    time.sleep(0.1)
out["finished"] = mission.is_mission_finished()
fm = t.flight_mode()
out["mode"], out["armed"] = getattr(fm, "name", str(fm)), t.armed()
p = t.position()
out["end"] = [p.latitude_deg, p.longitude_deg, p.relative_altitude_m]
print("RESULT " + json.dumps(out), flush=True)
"""


def _run_client(code: str, *args: object, timeout_s: float = 90.0) -> dict:
    proc = subprocess.Popen([sys.executable, "-c", code, *map(str, args)],
                            stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)
    try:
        out, _ = proc.communicate(timeout=timeout_s)
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait(5)
    lines = [line for line in out.splitlines() if line.startswith("RESULT ")]
    assert lines, out[-2000:]
    return json.loads(lines[-1][len("RESULT "):])


def test_mavsdk_mission_and_action_fly_the_px4_stub_to_its_last_item() -> None:
    sc = scenario(swarm={"vehicles": 1, "autopilot": "px4"})
    home = home_of(sc)
    with stub_running(sc, speed=3.0) as stub:
        r = _run_client(PX4_CLIENT, stub.ports[0], home.lat, home.lon)
    assert abs(r["amsl_m"] - 488.0) < 1.0, r  # PX4 SITL's home altitude
    assert 2.0 <= r["takeoff_alt_m"] <= 3.5, r  # MIS_TAKEOFF_ALT, 2.5 m
    assert r["finished"] and r["armed"] and r["mode"] in ("MISSION", "4"), r  # FlightMode.MISSION (4)
    last = (home.lat + 3e-4, home.lon + 3e-4)
    assert abs(r["end"][0] - last[0]) < 3e-5 and abs(r["end"][1] - last[1]) < 3e-5 and abs(r["end"][2] - 10.0) < 1.0, r


SERVER = r"""
import json, sys, time
from mavsdk import ComponentType, Configuration, Mavsdk
from mavsdk.plugins.mission_raw_server.mission_raw_server import MissionRawServer

port = int(sys.argv[1])
m = Mavsdk(Configuration.create_with_component_type(ComponentType.AUTOPILOT))
m.add_any_connection(f"udpout://127.0.0.1:{port}")
got = []
mrs = MissionRawServer(m.server_component())
mrs.subscribe_incoming_mission(lambda result, plan, user_data: got.append(
    [[i.seq, i.frame, i.command, i.current, i.x, i.y, i.z] for i in plan.mission_items]))
deadline = time.monotonic() + 30.0
while time.monotonic() < deadline and not got:
    time.sleep(0.05)
time.sleep(0.5)
print("RESULT " + json.dumps({"items": got[-1] if got else None}), flush=True)
"""


def test_the_gcs_uploads_to_mavsdks_mission_raw_server_and_mavsdk_holds_it_item_for_item() -> None:
    import socket
    import threading
    import time

    from pymavlink import mavutil

    from gcs.fleet.plan import MissionPlan
    from gcs.protocol.mission import MissionUpload, UploadCompleted
    from tests.sitl_stub.helpers import free_base_port

    port = free_base_port(1)
    gcs = mavutil.mavlink_connection(f"udpin:127.0.0.1:{port}", source_system=255, source_component=190)
    result: dict = {}
    server = threading.Thread(target=lambda: result.update(_run_client(SERVER, port, timeout_s=60.0)))
    server.start()
    try:
        hb = gcs.recv_match(type="HEARTBEAT", blocking=True, timeout=20)
        assert hb is not None and hb.autopilot == 0  # MAVSDK as a vehicle says MAV_AUTOPILOT_GENERIC
        plan = MissionPlan.of(home_of(scenario()), 25.0, [(10.0, 0.0), (20.0, 5.0), (30.0, -5.0)])
        items = plan.items(first_waypoint=0)  # the PX4 numbering: MAVSDK stores what it is sent
        up = MissionUpload(hb.get_srcSystem(), hb.get_srcComponent(), items, 255, 190)
        events: list = []
        for msg in up.start(time.monotonic()):
            gcs.mav.send(msg)
        deadline = time.monotonic() + 20.0
        while time.monotonic() < deadline and not events:
            msg = gcs.recv_msg()
            now = time.monotonic()
            for reply in (up.handle_message(msg, now) if msg is not None else []) + up.handle_timer(now):
                gcs.mav.send(reply)
            events += up.poll_events()
            time.sleep(0.005)
        assert events and isinstance(events[-1], UploadCompleted), events
    except socket.error:  # pragma: no cover
        raise
    finally:
        server.join(70)
        gcs.close()
    assert result.get("items") == [[it.seq, it.frame, it.command, it.current, it.x, it.y, it.z] for it in items], result
