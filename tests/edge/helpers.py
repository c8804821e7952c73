"""Shared helpers of the fan-out tests: free loopback endpoints, reports, watch subprocesses, a polled command channel."""
from __future__ import annotations

import json
import os
import socket
import subprocess
import sys
import threading
import time
from pathlib import Path

import numpy as np

from gcs.app.run import stop_process
from gcs.edge.operator_channel import OperatorChannel
from gcs.edge.operator_request import OperatorCommand
from gcs.edge.sink import PlanReport, StatusReport, VehicleReport
from models.estimator.snapshot import Estimate, JammerEstimate

ROOT = Path(__file__).resolve().parents[2]


def children(pid: int) -> list[int]:
    """The pids of process ``pid``'s children (none once it has ended)."""
    try:
        text = Path(f"/proc/{pid}/task/{pid}/children").read_text()
    except OSError:
        return []
    return [int(p) for p in text.split()]


def alive(pid: int) -> bool:
    """Whether process ``pid`` still runs (a zombie has ended)."""
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    stat = Path(f"/proc/{pid}/stat").read_text() if Path(f"/proc/{pid}/stat").exists() else ""
    return " Z " not in stat


def free_endpoint() -> str:
    """A zenoh TCP endpoint on 127.0.0.1 at a port the OS says is free now."""
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return f"tcp/127.0.0.1:{s.getsockname()[1]}"


def vehicle_report(sysid: int, t: float, link: str = "ok", p: float = 0.05) -> VehicleReport:
    """A plausible report of vehicle ``sysid`` flying east at 5 m/s."""
    return VehicleReport(
        sysid=sysid, t=t, x=5.0 * t, y=10.0 * sysid, alt_m=30.0, lat=36.3725, lon=127.3604 + 1e-5 * t,
        vx=5.0, vy=0.0, p=p, dpdt=0.001, p_source="reported", link=link, mode="AUTO", armed=True,
        mission_seq=1, mission_count=4, link_loss=0.01, rtt_s=0.02,
    )


def estimate(x: float = 150.0, y: float = 4.0, r_tau_m: float = 20.0, std_m: float = 5.0) -> Estimate:
    return Estimate([JammerEstimate(x, y, 0.966, r_tau_m, np.eye(2) * std_m**2, 2.0)], informative=True)


def plan_report(sysid: int, t: float) -> PlanReport:
    return PlanReport(sysid=sysid, t=t, waypoints=[(0.0, 0.0), (100.0, 30.0), (300.0, 0.0)], reason="replan", uploaded=True)


def status_report(t: float, tick: int, lost: list[int] | None = None) -> StatusReport:
    return StatusReport(
        t=t, tick=tick, vehicles=6, lost=lost or [], reached=[], uploads={"done": 6, "retries": 0, "failed": 0, "in_flight": 0},
        tick_ms=1.5, alerts=[], counters={"bad_frames": 0},
    )


class WatchProcess:
    """``antijam watch --json`` as a real subprocess; stdout lines collected on a thread."""

    def __init__(self, endpoint: str, *extra: str, swarm: str = "default") -> None:
        cmd = [sys.executable, "-m", "gcs.cli", "watch", "--json", "--connect", endpoint, "--swarm", swarm, *extra]
        env = dict(os.environ, PYTHONUNBUFFERED="1")
        self.proc = subprocess.Popen(cmd, cwd=ROOT, env=env, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
        self.lines: list[dict] = []
        self.bad: list[str] = []
        self._lock = threading.Lock()
        self._reader = threading.Thread(target=self._read, daemon=True)
        self._reader.start()

    def _read(self) -> None:
        assert self.proc.stdout is not None
        for line in self.proc.stdout:
            try:
                doc = json.loads(line)
            except json.JSONDecodeError:
                self.bad.append(line)
                continue
            with self._lock:
                self.lines.append(dict(doc, _rx=time.monotonic()))

    def snapshot(self) -> list[dict]:
        with self._lock:
            return list(self.lines)

    def wait_for(self, pred, timeout_s: float = 10.0) -> list[dict]:
        """Wait until ``pred(lines)`` holds; return the lines (the last look on timeout)."""
        deadline = time.monotonic() + timeout_s
        while time.monotonic() < deadline:
            lines = self.snapshot()
            if pred(lines):
                return lines
            if self.proc.poll() is not None:
                break
            time.sleep(0.05)
        return self.snapshot()

    def stop(self) -> str:
        """Kill by pid (SIGINT first, then SIGKILL); return stderr."""
        stop_process(self.proc, 5.0)
        self._reader.join(timeout=5)
        assert self.proc.stderr is not None
        return self.proc.stderr.read()


class PolledChannel:
    """An ``OperatorChannel`` on ``session`` with a control thread that polls it every 10 ms, as
    the GCS's loop does; ``handle`` applies a command (records it in ``applied``)."""

    def __init__(self, session, swarm: str, key: bytes | None, log_path: Path) -> None:
        self.applied: list[OperatorCommand] = []
        self.channel = OperatorChannel(session, swarm, key, self.handle, str(log_path), log_stream=open(os.devnull, "w"))
        self.stop = threading.Event()
        self.thread = threading.Thread(target=self._loop, daemon=True)
        self.thread.start()

    def handle(self, cmd: OperatorCommand) -> tuple[bool, str]:
        self.applied.append(cmd)
        return True, f"{cmd.command} applied"

    def _loop(self) -> None:
        while not self.stop.is_set():
            self.channel.poll()
            time.sleep(0.01)

    def close(self) -> None:
        self.stop.set()
        self.thread.join(timeout=5)
        self.channel.close()
