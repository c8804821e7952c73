"""deploy/zenoh/ end to end: router, stub, `antijam gcs` as a zenoh client, and a subscriber
that knows only the router. Telemetry of every vehicle flows through the router."""
from __future__ import annotations

import json
import subprocess
import sys
import time
from pathlib import Path

import zenoh

from gcs.app.run import free_port_block
from tests.deploy.helpers import ANTIJAM
from tests.deploy.test_router import client_config, free_tcp_port

ROOT = Path(__file__).resolve().parents[2]


def _gcs_config(path: Path, base_port: int, router_port: int, n: int) -> None:
    endpoints = "\n".join(f'[[endpoints]]\nurl = "udpout:127.0.0.1:{base_port + i}"' for i in range(n))
    path.write_text(
        f'swarm = "routed"\nvehicles = {n}\n{endpoints}\n\n'
        f'[zenoh]\nmode = "client"\nlisten = []\nconnect = ["tcp/127.0.0.1:{router_port}"]\n'
    )


def _stop(*procs: subprocess.Popen | None) -> None:
    for p in procs:
        if p is not None and p.poll() is None:
            p.terminate()
            try:
                p.wait(timeout=10)
            except subprocess.TimeoutExpired:
                p.kill()
                p.wait(timeout=10)


def test_gcs_and_subscriber_through_router(tmp_path: Path) -> None:
    n = 6
    router_port, base = free_tcp_port(), free_port_block(n)
    cfg = tmp_path / "gcs.toml"
    _gcs_config(cfg, base, router_port, n)
    router = stub = gcs = None
    try:
        router = subprocess.Popen(
            [ANTIJAM, "router", "--config", str(ROOT / "deploy/zenoh/router.json5"), "--listen", f"tcp/127.0.0.1:{router_port}"],
            stderr=subprocess.PIPE, text=True,
        )
        assert "listening on" in router.stderr.readline()
        stub = subprocess.Popen([ANTIJAM, "sitl", "--base-port", str(base), "--speed", "2", "--quiet"])
        seen: dict[int, int] = {}

        def on_sample(sample: zenoh.Sample) -> None:
            doc = json.loads(sample.payload.to_string())
            seen[doc["sysid"]] = seen.get(doc["sysid"], 0) + 1

        with zenoh.open(client_config(router_port)) as session:
            session.declare_subscriber("antijam/routed/vehicle/*/telemetry", on_sample)
            gcs = subprocess.Popen([ANTIJAM, "gcs", "--config", str(cfg)], stderr=subprocess.DEVNULL)
            deadline = time.monotonic() + 45
            while time.monotonic() < deadline and not (len(seen) == n and min(seen.values()) >= 5):
                assert gcs.poll() is None, "the GCS exited"
                time.sleep(0.2)
        assert sorted(seen) == list(range(1, n + 1)), seen
        assert min(seen.values()) >= 5, seen
    finally:
        _stop(gcs, stub, router)
