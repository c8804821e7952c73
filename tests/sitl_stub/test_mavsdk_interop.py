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

CLIENT = r"""
import json, math, sys, time
from mavsdk import ComponentType, Configuration, Mavsdk
from mavsdk.plugins.action import Action
from mavsdk.plugins.mission_raw import MissionItem, MissionRaw
from mavsdk.plugins.telemetry import Telemetry

port, lat, lon = int(sys.argv[1]), float(sys.argv[2]), float(sys.argv[3])
out = {}
m = Mavsdk(Configuration.create_with_component_type(ComponentType.GROUND_STATION))
m.add_any_connection(f"udpout://127.0.0.1:{port}")
s = m.first_autopilot(15.0)
out["sysid"] = s.get_system_id() if s is not None else None
t = Telemetry(s)
deadline = time.monotonic() + 10.0
while time.monotonic() < deadline and not (math.isfinite(t.position().latitude_deg) and t.position().latitude_deg != 0):
    time.sleep(0.1)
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
        proc = subprocess.Popen([sys.executable, "-c", CLIENT, str(stub.ports[0]), str(home.lat), str(home.lon)],
                                stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)
        try:
            out, _ = proc.communicate(timeout=60)
        finally:
            if proc.poll() is None:
                proc.kill()
                proc.wait(5)
    lines = [line for line in out.splitlines() if line.startswith("RESULT ")]
    assert lines, out[-2000:]
    r = json.loads(lines[-1][len("RESULT "):])
    assert r["sysid"] == 1
    assert abs(r["lat"] - home.lat) < 1e-3 and abs(r["lon"] - home.lon) < 1e-3, r
    assert r["back"] == r["sent"], r
    assert r["armed"] and r["rel_alt_m"] >= 10.0, r
