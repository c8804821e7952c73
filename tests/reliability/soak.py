"""Soak run: the stub and the GCS daemon (``antijam gcs``) fly for simulated hours at high speed.

``python -m tests.reliability.soak --sim-hours 1 --speed 50`` starts the stub with a
swarm whose target lies far enough east to keep it flying the whole time (past a jammer
it must fly round), and the GCS daemon as its own process against it, then samples the
daemon's resident memory and thread count from ``/proc/<pid>/status`` at the start (once
the first plan is flown) and at the end, and prints both. Steady means RSS grew less than
``RSS_GROWTH_MAX`` (5 %) and the thread count did not change. Everything is stopped by pid.
The daemon's output is drained all along (a full pipe would stall it) and the simulated
time flown is the stub's own (its truth file), not wall time multiplied by the speed.
The 24-hour soak (issue 13): ``python -m tests.reliability.soak --sim-hours 24 --speed 400``.
"""
from __future__ import annotations

import argparse
import json
import os
import signal
import subprocess
import sys
import tempfile
import threading
import time
from collections import deque
from pathlib import Path
from typing import Any

from gcs.app.run import ROOT, free_port_block
from tests.reliability.helpers import StubProc, small_scenario

RSS_GROWTH_MAX = 0.05
CRUISE_MPS = 5.0


def proc_status(pid: int) -> dict[str, int]:
    """VmRSS (kB) and Threads of a process, from /proc/<pid>/status."""
    out: dict[str, int] = {}
    for line in Path(f"/proc/{pid}/status").read_text().splitlines():
        key, _, value = line.partition(":")
        if key in ("VmRSS", "Threads"):
            out[key] = int(value.split()[0])
    return out


def _config(tmp: Path, base: int, n: int, target_x: float) -> Path:
    urls = ", ".join(f'{{ url = "udpout:127.0.0.1:{base + i}" }}' for i in range(n))
    cfg = tmp / "gcs.toml"
    cfg.write_text(f"endpoints = [{urls}]\nvehicles = {n}\nformation = \"line\"\ntarget = {{ x = {target_x}, y = 0.0 }}\n"
                   f"telemetry_hz = 5.0\n[zenoh]\nenabled = false\n", encoding="utf-8")
    return cfg


def soak(sim_s: float, speed: float, tmp: Path, n: int = 3, say: Any = print) -> dict[str, Any]:
    """Fly ``sim_s`` simulated seconds at ``speed``; the daemon's RSS and threads at start and end."""
    target_x = CRUISE_MPS * sim_s + 100.0
    sc = small_scenario(n=n, target_x=target_x, duration_s=sim_s + 600.0,
                        jammers=[{"x": min(600.0, target_x / 2), "y": 0.0, "r_tau_m": 20.0}])
    base = free_port_block(n)
    stub = StubProc(sc, tmp, speed, base=base, name="soak")
    env = dict(os.environ, PYTHONUNBUFFERED="1")
    gcs = subprocess.Popen([sys.executable, "-m", "gcs.cli", "gcs", "--config", str(_config(tmp, base, n, target_x))],
                           cwd=ROOT, env=env, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True,
                           start_new_session=True)
    lines: list[str] = []
    try:
        _wait_line(gcs, lines, "first plan", 90.0)
        tail: deque[str] = deque(lines[-5:], maxlen=20)
        threading.Thread(target=lambda: tail.extend(iter(gcs.stdout.readline, "")), daemon=True).start()  # type: ignore[union-attr]
        time.sleep(2.0)
        start = proc_status(gcs.pid)
        say(f"soak: start: GCS pid {gcs.pid} RSS {start['VmRSS'] / 1024:.1f} MiB, {start['Threads']} threads")
        end_at = time.monotonic() + 3.0 * sim_s / speed + 30.0  # a stub that cannot keep up stops here
        while time.monotonic() < end_at and _sim_t(stub.truth) < sim_s:
            if gcs.poll() is not None or stub.proc is None or stub.proc.poll() is not None:
                raise RuntimeError("a process exited during the soak: " + "".join(tail))
            time.sleep(min(2.0, max(end_at - time.monotonic(), 0.0)))
        flown_s = _sim_t(stub.truth)
        end = proc_status(gcs.pid)
        say(f"soak: end after {flown_s / 3600:.2f} simulated h (x{speed:g} asked): "
            f"RSS {end['VmRSS'] / 1024:.1f} MiB, {end['Threads']} threads")
    finally:
        if gcs.poll() is None:
            os.killpg(gcs.pid, signal.SIGINT)
            try:
                gcs.wait(20)
            except subprocess.TimeoutExpired:
                os.killpg(gcs.pid, signal.SIGKILL)
                gcs.wait(5)
        stub.stop()
    truth = json.loads(stub.truth.read_text(encoding="utf-8")) if stub.truth.exists() else {}
    growth = end["VmRSS"] / start["VmRSS"] - 1.0
    return {"sim_h": round(flown_s / 3600, 2), "speed": speed, "rss_start_mib": round(start["VmRSS"] / 1024, 1),
            "rss_end_mib": round(end["VmRSS"] / 1024, 1), "rss_growth": f"{growth:+.1%}",
            "threads_start": start["Threads"], "threads_end": end["Threads"],
            "jammed": sum(bool(v.get("jammed")) for v in truth.get("vehicles", {}).values())}


def _sim_t(truth: Path) -> float:
    """The stub's simulated time (s), from its truth file (0 before the first write)."""
    try:
        return float(json.loads(truth.read_text(encoding="utf-8"))["t_s"])
    except (OSError, ValueError, KeyError, TypeError):
        return 0.0


def _wait_line(proc: subprocess.Popen[str], lines: list[str], text: str, timeout_s: float) -> None:
    """Read the daemon's output until a line contains ``text`` (raises after ``timeout_s``)."""
    import selectors

    sel = selectors.DefaultSelector()
    assert proc.stdout is not None
    sel.register(proc.stdout, selectors.EVENT_READ)
    end = time.monotonic() + timeout_s
    try:
        while time.monotonic() < end:
            if sel.select(0.5):
                line = proc.stdout.readline()
                if not line:
                    break
                lines.append(line)
                if text in line:
                    return
    finally:
        sel.close()
    raise RuntimeError(f"the GCS never said {text!r}: {''.join(lines[-5:])}")


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(prog="python -m tests.reliability.soak", description=__doc__.splitlines()[0])
    p.add_argument("--sim-hours", type=float, default=1.0, help="simulated hours to fly")
    p.add_argument("--speed", type=float, default=50.0, help="stub clock speed (x real time)")
    p.add_argument("--vehicles", type=int, default=3)
    a = p.parse_args(argv)
    with tempfile.TemporaryDirectory() as d:
        row = soak(a.sim_hours * 3600.0, a.speed, Path(d), a.vehicles)
    print(json.dumps(row))
    steady = row["threads_start"] == row["threads_end"] and row["rss_end_mib"] < row["rss_start_mib"] * (1 + RSS_GROWTH_MAX)
    print("steady" if steady else "NOT steady")
    return 0 if steady else 1


if __name__ == "__main__":
    sys.exit(main())
