"""Helpers of the restart tests: ``antijam gcs`` as its own process, and the stub's truth file.

The GCS daemon runs as ``python -m gcs.cli gcs --config FILE`` in its own process group,
its log (stdout and stderr) in a file; it is stopped by its pid (SIGINT, then SIGKILL
after a timeout) or killed with SIGKILL as a crash. The stub's truth file is the ground
truth the GCS never sees: whether each vehicle finished its mission, was jammed, where it is.
"""
from __future__ import annotations

import json
import math
import os
import signal
import subprocess
import sys
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

from gcs.app.config import config_for_scenario
from models.world.scenario import Scenario

ROOT = Path(__file__).resolve().parents[2]


def gcs_config_file(sc: Scenario, base: int, tmp: Path, name: str = "gcs.json", **overrides: Any) -> Path:
    """The demo's GCS config for a stub at ``base`` (zenoh off), as a JSON file."""
    cfg = config_for_scenario(sc, base, **{"zenoh": {"enabled": False}, **overrides})
    p = tmp / name
    p.write_text(cfg.model_dump_json(exclude_none=True), encoding="utf-8")
    return p


class GcsProc:
    """One ``antijam gcs`` daemon process with its log file."""

    def __init__(self, config: Path, log: Path) -> None:
        self.log_path = log
        env = dict(os.environ, PYTHONPATH=str(ROOT) + os.pathsep + os.environ.get("PYTHONPATH", ""))
        with open(log, "wb") as f:
            self.proc: subprocess.Popen[bytes] | None = subprocess.Popen(
                [sys.executable, "-m", "gcs.cli", "gcs", "--config", str(config)], cwd=ROOT, env=env,
                stdin=subprocess.DEVNULL, stdout=f, stderr=subprocess.STDOUT, start_new_session=True)
        self.started_at = time.monotonic()

    def log(self) -> str:
        return self.log_path.read_text(encoding="utf-8", errors="replace")

    def wait_for(self, text: str, timeout_s: float) -> bool:
        """Until ``text`` is in the log (True) or ``timeout_s`` wall seconds pass (False)."""
        return wait(lambda: text in self.log(), timeout_s)

    def kill(self) -> None:
        """SIGKILL, as a crash."""
        if self.proc is not None and self.proc.poll() is None:
            os.killpg(self.proc.pid, signal.SIGKILL)
            self.proc.wait(5)
        self.proc = None

    def stop(self, timeout_s: float = 10.0) -> None:
        """SIGINT, then SIGKILL after ``timeout_s``."""
        if self.proc is None:
            return
        if self.proc.poll() is None:
            self.proc.send_signal(signal.SIGINT)
            try:
                self.proc.wait(timeout_s)
            except subprocess.TimeoutExpired:
                self.kill()
        self.proc = None


def wait(cond: Callable[[], bool], timeout_s: float, period_s: float = 0.1) -> bool:
    """Poll ``cond`` until True or ``timeout_s`` wall seconds pass."""
    end = time.monotonic() + timeout_s
    while time.monotonic() < end:
        if cond():
            return True
        time.sleep(period_s)
    return cond()


def read_truth(path: Path) -> dict[str, Any] | None:
    """The stub's truth document, or None before it is written."""
    try:
        return json.loads(path.read_text(encoding="utf-8"))
    except (OSError, ValueError):
        return None


def all_done(truth: dict[str, Any] | None) -> bool:
    """Every vehicle flew its whole mission, and none is jammed."""
    if not truth:
        return False
    vs = truth["vehicles"].values()
    return all(v["mission_done"] for v in vs) or any(v["jammed"] for v in vs)


def min_x(truth: dict[str, Any] | None) -> float:
    """The westmost vehicle's x (m): how far the whole swarm has come east."""
    return min((v["x"] for v in truth["vehicles"].values()), default=-math.inf) if truth else -math.inf


def outcome(truth: dict[str, Any], target: tuple[float, float], radius_m: float) -> dict[str, Any]:
    """Per the truth: vehicles done within ``radius_m`` of the target, jammed ones, clearance."""
    vs = truth["vehicles"]
    arrived = sorted(int(s) for s, v in vs.items()
                     if v["mission_done"] and not v["jammed"] and math.dist((v["x"], v["y"]), target) <= radius_m)
    jammed = sorted(int(s) for s, v in vs.items() if v["jammed"])
    return {"arrived": arrived, "jammed": jammed, "min_clearance_m": truth.get("min_clearance_m"), "n": len(vs)}
