"""A standard ground station against the stub (issue 2, Must show): MAVProxy over real UDP.

MAVProxy (``--master=udpout:127.0.0.1:PORT``) reads commands on stdin once it has seen
a heartbeat: ``wp load`` of a QGC WPL 110 file, ``wp list``, ``wp save`` must round-trip
the mission item for item, and ``mode GUIDED`` / ``arm throttle`` must work.
"""
from __future__ import annotations

import os
import queue
import subprocess
import sys
import threading
import time
from pathlib import Path

import pytest

from gcs.protocol.mission import MissionItem, dump_wpl, load_wpl, waypoint
from tests.sitl_stub.helpers import home_of, scenario, stub_running

pytest.importorskip("MAVProxy")


def _mission(sc) -> list[MissionItem]:
    """Home and three waypoints with lat/lon on 6 decimals (what ``wp save`` writes back)."""
    home = home_of(sc)
    items = [waypoint(0, home.lat, home.lon, 0.0)]
    for k, (dlat, dlon) in enumerate([(1e-4, 1e-4), (2e-4, 1e-4), (2e-4, 3e-4)], start=1):
        items.append(waypoint(k, round(home.lat + dlat, 6), round(home.lon + dlon, 6), 20.0, accept_radius_m=2.0))
    return items


class _Lines:
    """MAVProxy's stdout, read in a thread so the pipe never fills."""

    def __init__(self, proc: subprocess.Popen) -> None:
        self.q: queue.Queue[str] = queue.Queue()
        self.seen: list[str] = []
        threading.Thread(target=self._pump, args=(proc,), daemon=True).start()

    def _pump(self, proc: subprocess.Popen) -> None:
        for line in proc.stdout:  # type: ignore[union-attr]
            self.q.put(line)

    def wait_for(self, text: str, timeout: float) -> bool:
        if any(text in s for s in self.seen):
            return True
        end = time.monotonic() + timeout
        while time.monotonic() < end:
            try:
                line = self.q.get(timeout=0.1)
            except queue.Empty:
                continue
            self.seen.append(line)
            if text in line:
                return True
        return False


def test_mavproxy_loads_lists_and_saves_a_mission_and_arms(tmp_path: Path) -> None:
    sc = scenario(swarm={"vehicles": 2})
    wp_in, wp_out = tmp_path / "mission.txt", tmp_path / "saved.txt"
    items = _mission(sc)
    wp_in.write_text(dump_wpl(items))
    with stub_running(sc, speed=2.0) as stub:
        cmd = [sys.executable, "-m", "MAVProxy.mavproxy", f"--master=udpout:127.0.0.1:{stub.ports[0]}",
               f"--state-basedir={tmp_path}", "--aircraft=stub"]
        env = dict(os.environ, HOME=str(tmp_path))
        proc = subprocess.Popen(cmd, stdin=subprocess.PIPE, stdout=subprocess.PIPE, stderr=subprocess.STDOUT,
                                text=True, cwd=tmp_path, env=env)
        out = _Lines(proc)

        def send(line: str) -> None:
            proc.stdin.write(line + "\n")  # type: ignore[union-attr]
            proc.stdin.flush()  # type: ignore[union-attr]

        try:
            assert out.wait_for("online system 1", 30.0), "".join(out.seen)
            send(f"wp load {wp_in}")
            assert out.wait_for("MISSION_ACK: TYPE_MISSION: ACCEPTED", 15.0), "".join(out.seen)
            assert stub.vehicles[0].mission.items == tuple(items)  # what the vehicle now holds
            send("wp list")
            assert out.wait_for(f"Requesting {len(items)} waypoints", 10.0), "".join(out.seen)
            send(f"wp save {wp_out}")
            assert out.wait_for(f"Saved {len(items)} waypoints to {wp_out}", 15.0), "".join(out.seen)
            assert load_wpl(wp_out.read_text()) == items
            send("mode GUIDED")
            assert out.wait_for("Mode GUIDED", 10.0), "".join(out.seen)
            send("arm throttle")
            assert out.wait_for("ARMED", 10.0), "".join(out.seen)
            assert stub.truth()["vehicles"]["1"]["armed"] and stub.truth()["vehicles"]["1"]["mode"] == "GUIDED"
        finally:
            if proc.poll() is None:  # MAVProxy sat out SIGTERM for the whole 5 s: kill it by its pid
                proc.kill()
                proc.wait(timeout=5)
