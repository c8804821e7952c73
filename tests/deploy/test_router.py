"""`antijam router` from deploy/zenoh/: clients that only know the router see each other's data."""
from __future__ import annotations

import json
import socket
import subprocess
import sys
import time
from pathlib import Path

import pytest
import zenoh

ROOT = Path(__file__).resolve().parents[2]
ANTIJAM = [sys.executable, "-m", "gcs.cli"]


def free_tcp_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def client_config(port: int) -> zenoh.Config:
    conf = zenoh.Config.from_file(str(ROOT / "deploy" / "zenoh" / "watch-client.json5"))
    conf.insert_json5("connect/endpoints", json.dumps([f"tcp/127.0.0.1:{port}"]))
    return conf


PUBLISHER = """
import json, sys, time, zenoh
conf = zenoh.Config.from_file(sys.argv[1])
conf.insert_json5("connect/endpoints", json.dumps([sys.argv[2]]))
with zenoh.open(conf) as s:
    pub = s.declare_publisher("antijam/test/vehicle/1/telemetry")
    for i in range(200):
        pub.put(json.dumps({"schema": "test", "t": i}))
        time.sleep(0.02)
"""


def test_router_relays_between_clients(tmp_path: Path) -> None:
    port = free_tcp_port()
    router = subprocess.Popen(
        [*ANTIJAM, "router", "--config", str(ROOT / "deploy" / "zenoh" / "router.json5"), "--listen", f"tcp/127.0.0.1:{port}"],
        stderr=subprocess.PIPE, text=True,
    )
    pub = None
    try:
        assert "listening on" in router.stderr.readline()
        got: list[dict] = []
        with zenoh.open(client_config(port)) as session:
            session.declare_subscriber("antijam/test/**", lambda s: got.append(json.loads(s.payload.to_string())))
            pub = subprocess.Popen(
                [sys.executable, "-c", PUBLISHER, str(ROOT / "deploy" / "zenoh" / "gcs-client.json5"), f"tcp/127.0.0.1:{port}"]
            )
            deadline = time.monotonic() + 20
            while len(got) < 20 and time.monotonic() < deadline:
                time.sleep(0.05)
        assert len(got) >= 20, f"only {len(got)} messages through the router"
        assert all(m["schema"] == "test" for m in got)
    finally:
        for p in (pub, router):
            if p is not None:
                p.kill()
                p.wait(timeout=10)


def test_router_bad_config_one_line_exit_2(tmp_path: Path) -> None:
    bad = tmp_path / "bad.json5"
    bad.write_text("{ mode: 'router', listen: { endpoints: 12 } }")
    r = subprocess.run([*ANTIJAM, "router", "--config", str(bad)], capture_output=True, text=True, timeout=30)
    assert r.returncode == 2
    lines = r.stderr.strip().splitlines()
    assert len(lines) == 1 and str(bad) in lines[0] and "not a valid zenoh config" in lines[0]
