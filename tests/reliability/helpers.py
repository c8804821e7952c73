"""Shared helpers of the reliability tests: the stub as a process, the GCS in this one, figures.

Everything is real: the stub is ``python -m sitl_stub`` on free UDP ports (stopped by its
pid), the GCS is ``gcs.app.service.Service`` over real sockets. ``record`` files a figure for
the matrix that ``tests/reliability/conftest.py`` prints at the end of the session.
"""
from __future__ import annotations

import os
import signal
import subprocess
import time
from collections.abc import Callable, Iterator
from contextlib import contextmanager
from pathlib import Path
from typing import Any

from gcs.app.config import config_for_scenario
from gcs.app.run import free_port_block, start_stub, stop_stub
from gcs.app.service import Service
from models.world.scenario import Scenario, parse_scenario

KEY_HEX = "5a" * 4 + "0123456789abcdef" * 3 + "c3" * 4  # 64 hex digits: a test swarm key
OTHER_KEY_HEX = "77" * 32

# Figures gathered for the session's matrix: section -> list of rows (dicts).
MATRIX: dict[str, list[dict[str, Any]]] = {}


def record(section: str, **row: Any) -> None:
    """Add one row to the reliability matrix (printed once, at the end of the session)."""
    MATRIX.setdefault(section, []).append(row)


def small_scenario(n: int = 2, target_x: float = 80.0, duration_s: float = 600.0, **kw: Any) -> Scenario:
    """``n`` vehicles flying ``target_x`` m east, the jammer far off their way (no jamming)."""
    data: dict[str, Any] = {"duration_s": duration_s, "swarm": {"vehicles": n, "formation": "line", "spacing_m": 10.0},
                            "target": {"x": target_x, "y": 0.0}, "jammers": [{"x": 0.0, "y": 400.0, "r_tau_m": 10.0}]}
    data.update(kw)
    return parse_scenario(data, "<reliability>")


def key_file(tmp: Path, hex_key: str = KEY_HEX, name: str = "swarm.key") -> Path:
    p = tmp / name
    p.write_text(hex_key + "\n", encoding="ascii")
    p.chmod(0o600)
    return p


class StubProc:
    """One ``python -m sitl_stub`` process: its base port, truth file, kill and restart."""

    def __init__(self, sc: Scenario, tmp: Path, speed: float, extra: tuple[str, ...] = (), base: int | None = None,
                 name: str = "stub") -> None:
        self.sc, self.speed, self.extra = sc, speed, extra
        self.file = tmp / f"{name}-scenario.json"
        self.file.write_text(sc.model_dump_json(), encoding="utf-8")
        self.truth = tmp / f"{name}-truth.json"
        self.base = base if base is not None else free_port_block(sc.swarm.vehicles)
        self.proc: subprocess.Popen[bytes] | None = None
        self.start()

    def start(self) -> None:
        self.proc = start_stub(self.file, self.base, self.speed, self.truth, self.extra)

    def kill(self) -> None:
        """SIGKILL, as a crash."""
        if self.proc is not None and self.proc.poll() is None:
            os.killpg(self.proc.pid, signal.SIGKILL)
            self.proc.wait(5)

    def stop(self) -> str:
        if self.proc is None:
            return ""
        err = stop_stub(self.proc)
        self.proc = None
        return err


@contextmanager
def stub_process(sc: Scenario, tmp: Path, speed: float = 10.0, extra: tuple[str, ...] = (),
                 name: str = "stub") -> Iterator[StubProc]:
    stub = StubProc(sc, tmp, speed, extra, name=name)
    try:
        yield stub
    finally:
        stub.stop()


@contextmanager
def service(sc: Scenario, base: int, **overrides: Any) -> Iterator[Service]:
    """The GCS (no estimator: straight flight, fast start) on ``udpout`` endpoints to the stub."""
    cfg = config_for_scenario(sc, base, **{"zenoh": {"enabled": False}, **overrides})
    svc = Service(cfg, (), None)
    svc.open()
    try:
        yield svc
    finally:
        svc.close()


def step_until(svc: Service, cond: Callable[[], bool], timeout_s: float, also: Callable[[], None] | None = None) -> bool:
    """Step the service until ``cond()`` (True) or ``timeout_s`` wall seconds pass (False)."""
    end = time.monotonic() + timeout_s
    while time.monotonic() < end:
        svc.step()
        if also is not None:
            also()
        if cond():
            return True
    return False


def uploaded(svc: Service, n: int) -> bool:
    """At least ``n`` vehicles were told to fly a mission (upload, then AUTO/start accepted)."""
    return sum(1 for s in svc.swarm.vehicles if svc.uploader.active_version(s) > 0) >= n
