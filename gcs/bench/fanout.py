"""Fan-out: how fast the GCS's ``ZenohSink`` publishes, and how late a subscriber process sees it.

The sink (``gcs.edge.fanout.ZenohSink``, its default per-key rate limits) listens on a free
loopback TCP port; a subscriber process (``gcs.bench.subscriber``) connects, peer mode,
no scouting. For ``seconds`` the benchmark calls ``on_telemetry`` for 100 vehicles at
20 Hz each (the payload ``t`` set to the wall clock, so the subscriber can measure
latency), then, as the baseline, puts the same number of small JSON payloads with a
bare ``session.put`` from a second session in this process.
"""
from __future__ import annotations

import json
import os
import selectors
import socket
import subprocess
import sys
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

from gcs.bench.stats import summary
from gcs.edge.sink import VehicleReport

ROOT = Path(__file__).resolve().parents[2]
VEHICLES, HZ = 100, 20.0
SWARM = "bench"


def _free_tcp_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def _line(proc: subprocess.Popen, timeout_s: float) -> str:
    sel = selectors.DefaultSelector()
    sel.register(proc.stdout, selectors.EVENT_READ)  # type: ignore[arg-type]
    ok = sel.select(timeout_s)
    sel.close()
    return proc.stdout.readline() if ok else ""  # type: ignore[union-attr]


def _report(sysid: int, t: float) -> VehicleReport:
    return VehicleReport(sysid=sysid, t=t, x=1.0, y=2.0, alt_m=30.0, lat=36.37, lon=127.36, vx=5.0, vy=0.0, p=0.01,
                         dpdt=0.0, p_source="reported", link="ok", mode="AUTO", armed=True, mission_seq=1,
                         mission_count=5)


def _drive(put: Callable[[int, float], None], seconds: float) -> int:
    """Call ``put(sysid, wall)`` for every vehicle at HZ for ``seconds``; returns the calls."""
    calls, t0 = 0, time.monotonic()
    k = 0
    while time.monotonic() - t0 < seconds:
        for s in range(1, VEHICLES + 1):
            put(s, time.time())
            calls += 1
        k += 1
        time.sleep(max(0.0, t0 + k / HZ - time.monotonic()))
    return calls


def run_fanout(seconds: float, say: Callable[[str], None] = lambda s: None, settle_s: float = 0.5) -> dict[str, Any]:
    """Drive the sink, then bare puts, ``seconds`` each; ``settle_s``: wall seconds let pass for
    the last samples to arrive and for the second session's routes."""
    import zenoh

    from gcs.edge.fanout import ZenohSink, session_config

    port = _free_tcp_port()
    sink = ZenohSink(swarm=SWARM, listen=f"tcp/127.0.0.1:{port}")
    env = dict(os.environ, PYTHONPATH=str(ROOT) + os.pathsep + os.environ.get("PYTHONPATH", ""))
    proc = subprocess.Popen([sys.executable, "-m", "gcs.bench.subscriber", "--connect", f"tcp/127.0.0.1:{port}",
                             "--key", f"antijam/{SWARM}/**"], cwd=ROOT, env=env, stdin=subprocess.PIPE,
                            stdout=subprocess.PIPE, text=True, start_new_session=True)
    raw = None
    try:
        if _line(proc, 30.0).strip() != "ready":
            raise RuntimeError("the subscriber process did not start")
        offered = _drive(lambda s, t: sink.on_telemetry(_report(s, t)), seconds)
        time.sleep(settle_s)
        st = sink.stats()
        published, call_us = st.published, st.call_us_mean
        say(f"fanout: sink offered {offered} reports in {seconds:g} s")
        raw = zenoh.open(session_config(connect=f"tcp/127.0.0.1:{port}"))
        time.sleep(settle_s)
        pubs = {s: raw.declare_publisher(f"antijam/{SWARM}/raw/{s}") for s in range(1, VEHICLES + 1)}
        raw_calls = _drive(lambda s, t: pubs[s].put(json.dumps({"t": t})), seconds)
        say(f"fanout: bare put offered {raw_calls} in {seconds:g} s")
        time.sleep(settle_s)
        proc.stdin.write("stop\n")  # type: ignore[union-attr]
        proc.stdin.flush()  # type: ignore[union-attr]
        got = json.loads(_line(proc, 15.0) or "{}")
    finally:
        sink.close()
        if raw is not None:
            raw.close()
        if proc.poll() is None:
            try:
                proc.wait(5)
            except subprocess.TimeoutExpired:
                proc.kill()
                proc.wait(5)
    tel, base = got.get("vehicle", {}), got.get("raw", {})
    return {
        "offered_per_s": round(offered / seconds), "published_per_s": round(published / seconds) if published else None,
        "received_per_s": round(tel.get("count", 0) / seconds), "latency_ms": summary(tel.get("latency_ms", [])),
        "raw_put_per_s": round(base.get("count", 0) / seconds), "raw_latency_ms": summary(base.get("latency_ms", [])),
        "rate_limit_hz_per_vehicle": 5.0, "vehicles": VEHICLES, "sink_call_us_mean": round(call_us, 2),
    }
