"""Issue 8 item 5: two GCS processes, each owning three of one stub's six vehicles, fly the
paper scenario together through one zenoh router, sharing measurements over zenoh.

Real parts only: `antijam router`, one `antijam sitl` process with six vehicles on free
UDP ports, and two `antijam gcs` daemons started from deploy/gcs/two-gcs-{a,b}.toml with
their ports overridden from the environment. Ground truth comes from the stub's truth
file; what each GCS estimated with comes from its status on zenoh.
"""
from __future__ import annotations

import json
import math
import os
import signal
import subprocess
import threading
import time
from pathlib import Path
from typing import Any

import zenoh

from gcs.app.config import load_config
from gcs.app.report import REACHED_RADIUS_M, GcsRecord, build_report
from gcs.app.run import free_port_block
from models.world import formation
from models.world.scenario import Scenario
from tests.deploy.helpers import ANTIJAM
from tests.deploy.test_router import client_config, free_tcp_port

ROOT = Path(__file__).resolve().parents[2]
CONFIGS = {"a": ROOT / "deploy/gcs/two-gcs-a.toml", "b": ROOT / "deploy/gcs/two-gcs-b.toml"}
SPEED = 10.0  # the demo's speed (control loop and rates are in vehicle time); at 20 the parts' peer rows went stale on a loaded machine
WALL_LIMIT_S = 50.0


def _expected_slots(sc: Scenario) -> dict[int, tuple[float, float]]:
    """The paper formation at the target; slot r for sysid r + 1 (gcs.control.slots.part_goals' rule)."""
    heading = math.atan2(sc.target.y - sc.swarm.start.y, sc.target.x - sc.swarm.start.x)
    offs = formation.slots(sc.swarm.vehicles, sc.swarm.formation, sc.swarm.spacing_m, heading)
    return {i + 1: (sc.target.x + float(x), sc.target.y + float(y)) for i, (x, y) in enumerate(offs)}


def _stop(*procs: subprocess.Popen | None) -> None:
    for p in procs:
        if p is not None and p.poll() is None:
            p.send_signal(signal.SIGINT)
    for p in procs:
        if p is None:
            continue
        try:
            p.wait(timeout=10)
        except subprocess.TimeoutExpired:
            p.kill()
            p.wait(timeout=10)


def _read_truth(path: Path) -> dict[str, Any] | None:
    try:
        return json.loads(path.read_text(encoding="utf-8"))
    except (OSError, json.JSONDecodeError):
        return None


class _Listener:
    """Statuses and plans of the swarm on zenoh, as a subscriber through the router sees them."""

    def __init__(self) -> None:
        self.lock = threading.Lock()
        self.statuses: list[dict[str, Any]] = []
        self.plans: dict[int, dict[str, Any]] = {}

    def status(self, sample: zenoh.Sample) -> None:
        with self.lock:
            self.statuses.append(json.loads(sample.payload.to_string()))

    def plan(self, sample: zenoh.Sample) -> None:
        doc = json.loads(sample.payload.to_string())
        with self.lock:
            self.plans[doc["sysid"]] = doc


def _gcs(part: str, base: int, router_port: int, log: Path) -> subprocess.Popen:
    first = base if part == "a" else base + 3
    env = dict(os.environ,
               ANTIJAM_GCS_ENDPOINTS=json.dumps([f"udpout:127.0.0.1:{first + i}" for i in range(3)]),
               ANTIJAM_GCS_ZENOH__CONNECT=json.dumps([f"tcp/127.0.0.1:{router_port}"]))
    return subprocess.Popen([ANTIJAM, "gcs", "--config", str(CONFIGS[part])], env=env, stdin=subprocess.DEVNULL,
                            stdout=log.open("w"), stderr=subprocess.STDOUT)


def _wait_for_final_statuses(heard: _Listener, deadline: float) -> None:
    """Until each part has published a status after all of its own vehicles arrived."""
    while time.monotonic() < deadline:
        with heard.lock:
            done = {tuple(st["reached"]) for st in heard.statuses}
        if {(1, 2, 3), (4, 5, 6)} <= done:
            return
        time.sleep(0.1)


def _fly(tmp_path: Path, sc: Scenario) -> tuple[dict[str, Any] | None, _Listener, list[int | None]]:
    router_port, base = free_tcp_port(), free_port_block(sc.swarm.vehicles)
    truth_file = tmp_path / "truth.json"
    heard = _Listener()
    router = stub = a = b = None
    try:
        router = subprocess.Popen([ANTIJAM, "router", "--config", str(ROOT / "deploy/zenoh/router.json5"),
                                   "--listen", f"tcp/127.0.0.1:{router_port}"], stderr=subprocess.PIPE, text=True)
        assert "listening on" in router.stderr.readline()
        with zenoh.open(client_config(router_port)) as session:
            session.declare_subscriber("antijam/parts/status", heard.status)
            session.declare_subscriber("antijam/parts/vehicle/*/plan", heard.plan)
            stub = subprocess.Popen([ANTIJAM, "sitl", "--base-port", str(base), "--speed", str(SPEED),
                                     "--truth-out", str(truth_file), "--quiet"], stdin=subprocess.DEVNULL)
            a = _gcs("a", base, router_port, tmp_path / "gcs-a.log")
            b = _gcs("b", base, router_port, tmp_path / "gcs-b.log")
            deadline = time.monotonic() + WALL_LIMIT_S
            while time.monotonic() < deadline:
                assert all(p.poll() is None for p in (stub, a, b)), "a process exited early"
                truth = _read_truth(truth_file)
                if truth and len(truth["vehicles"]) == 6 and all(v["mission_done"] for v in truth["vehicles"].values()):
                    break
                time.sleep(0.2)
            _wait_for_final_statuses(heard, deadline + 5.0)
    finally:
        _stop(a, b, stub, router)
    return _read_truth(truth_file), heard, [p.returncode if p else None for p in (a, b)]


def test_two_gcs_fly_one_swarm(tmp_path: Path) -> None:
    sc = Scenario()
    assert all(load_config(p).swarm_size == 6 for p in CONFIGS.values())
    truth, heard, codes = _fly(tmp_path, sc)
    logs = {p: (tmp_path / f"gcs-{p}.log").read_text(errors="replace")[-2000:] for p in "ab"}
    assert truth is not None, logs
    slots = _expected_slots(sc)
    report = build_report(truth, GcsRecord(goals=slots), sc.world.comm_range_m)
    assert report["jammed"] == [], report
    assert report["reached"] == [1, 2, 3, 4, 5, 6], (report, logs)
    assert report["regrouped"], report
    assert report["min_clearance_m"] > 0, report
    # each part planned its own vehicles to their own, distinct slots of one formation
    with heard.lock:
        plans, statuses = dict(heard.plans), list(heard.statuses)
    assert sorted(plans) == [1, 2, 3, 4, 5, 6]
    for s, doc in plans.items():
        assert math.dist(doc["waypoints"][-1], slots[s]) < REACHED_RADIUS_M, (s, doc["waypoints"][-1], slots[s])
    # each part estimated with all six vehicles, three of them heard from the other part
    for own in ([1, 2, 3], [4, 5, 6]):
        mine = [st for st in statuses if st["reached"] == own]
        assert mine, f"no status from the part owning {own}"
        assert any(st["counters"]["vehicles_seen"] == 6 and st["counters"]["peer_vehicles"] == 3 for st in mine), mine[-1]
        assert all(st["counters"].get("peer_bad_payloads", 0) == 0 for st in mine)
    assert codes == [0, 0], logs
    # the vehicles report JAM_P, and each part's estimator knows it through the merged snapshot: no part
    # takes every P for link loss and slows the swarm to the blind cruise (before the merge kept
    # p_reported, both did, and the flight took 172 s of vehicle time instead of 136)
    for p in "ab":
        assert "blind cruise" not in (tmp_path / f"gcs-{p}.log").read_text(errors="replace"), p
