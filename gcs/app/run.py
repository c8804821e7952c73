"""One flight of a scenario: the stub as its own process, the GCS in this one, a report.

The GCS's log lines of the flight go to ``gcs.log`` beside the report (its decision log).

Shared by ``antijam demo`` and ``antijam sweep``. The stub is started with
``python -m sitl_stub`` (the GCS never imports it) on free UDP ports, the GCS flies
until every vehicle has arrived or is lost or the scenario's ``duration_s`` has passed
in vehicle time (with a wall-clock guard), then the stub is stopped by its pid and its
ground-truth file read into ``report.json``.
"""
from __future__ import annotations

import json
import os
import signal
import socket
import subprocess
import sys
import threading
import time
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from gcs.app.config import GcsConfig, config_for_scenario
from gcs.app.report import build_report, write_report
from gcs.app.assembly import make_estimator
from gcs.app.logline import LogLines
from gcs.app.service import Service
from gcs.edge.sink import Sink
from models.world.scenario import Scenario

ROOT = Path(__file__).resolve().parents[2]
# Wall seconds the stub gets to come up, and to write its truth file after SIGINT.
STUB_START_S = 20.0
STUB_STOP_S = 10.0
# Port blocks tried: free_port_block's ports are free when it looks, but another process
# may bind one before the stub does (parallel sweeps, other test runs).
STUB_TRIES = 3


class RunError(RuntimeError):
    """The run could not be made (the stub did not start, no truth file)."""


class _StubDidNotStart(RuntimeError):
    """The stub exited before any vehicle was heard (a port taken since we looked?)."""


def free_port_block(n: int, tries: int = 50) -> int:
    """A base port P with UDP P..P+n-1 all free on 127.0.0.1 now (the OS picks P)."""
    for _ in range(tries):
        with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
            s.bind(("127.0.0.1", 0))
            base = s.getsockname()[1]
        if base + n > 65535:
            continue
        socks = []
        try:
            for i in range(n):
                t = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
                socks.append(t)
                t.bind(("127.0.0.1", base + i))
            return base
        except OSError:
            continue
        finally:
            for t in socks:
                t.close()
    raise RunError(f"no block of {n} free UDP ports found")


def start_stub(scenario_file: Path, base_port: int, speed: float, truth_out: Path, extra: Sequence[str] = ()) -> subprocess.Popen:
    """Start ``python -m sitl_stub`` as its own process (in its own process group)."""
    cmd = [sys.executable, "-m", "sitl_stub", "--scenario", str(scenario_file), "--base-port", str(base_port),
           "--speed", str(speed), "--truth-out", str(truth_out), "--quiet", *extra]
    env = dict(os.environ, PYTHONPATH=str(ROOT) + os.pathsep + os.environ.get("PYTHONPATH", ""))
    return subprocess.Popen(cmd, cwd=ROOT, env=env, stdin=subprocess.DEVNULL, stdout=subprocess.DEVNULL,
                            stderr=subprocess.PIPE, start_new_session=True)


def stop_process(proc: subprocess.Popen, timeout_s: float) -> None:
    """End a process by its pid: SIGINT, then SIGKILL after ``timeout_s``."""
    if proc.poll() is None:
        proc.send_signal(signal.SIGINT)
        try:
            proc.wait(timeout_s)
        except subprocess.TimeoutExpired:
            proc.kill()
            proc.wait(5)


def stop_stub(proc: subprocess.Popen, timeout_s: float = STUB_STOP_S) -> str:
    """SIGINT, then SIGKILL after ``timeout_s``; returns the tail of its stderr."""
    stop_process(proc, timeout_s)
    err = proc.stderr.read().decode(errors="replace") if proc.stderr else ""
    return err[-2000:]


@dataclass
class RunResult:
    report: dict[str, Any]
    wall_s: float
    out_dir: Path
    interrupted: bool = False  # stopped by SIGINT/SIGTERM: the report holds what was known then

    def failures(self) -> list[str]:
        """Why the run failed, one line each (empty: every vehicle reached the target unjammed)."""
        r, why = self.report, []
        missing = sorted(set(range(1, int(r["vehicles"]) + 1)) - set(r["reached"]))
        if missing:
            why.append(f"vehicle(s) {missing} did not reach the target")
        if r["jammed"]:
            why.append(f"vehicle(s) {r['jammed']} were jammed")
        if self.interrupted:
            why.append("interrupted")
        return why


def fly(scenario: Scenario, out_dir: Path, speed: float = 10.0, *, sinks: Sequence[Sink] = (),
        avoidance: bool = True, progress: Callable[[str], None] | None = None,
        estimator: Any = None, stub_args: Sequence[str] = (), config: Mapping[str, Any] | None = None,
        estimator_for: Callable[[GcsConfig], Any] = make_estimator,
        stop: threading.Event | None = None) -> RunResult:
    """Fly ``scenario`` once; writes ``out_dir/report.json`` (and the stub's truth.json).

    ``stop``: set it (a signal handler's one safe act) to end the flight between two ticks as
    if interrupted: the stub is stopped and what is known reported. A KeyboardInterrupt does
    the same, but lands wherever the main thread is (inside a lock, a worker's hand-off).

    ``config``: GCS config fields over the demo's (``{"heartbeat_timeout_s": 1.0}``: a
    silent vehicle is lost after 1 wall second instead of 3); ``avoidance`` wins over
    a key of that name in it. Without ``estimator``, ``estimator_for(cfg)`` makes one
    while the stub boots."""
    out_dir.mkdir(parents=True, exist_ok=True)
    scen_file = out_dir / "scenario.json"
    scen_file.write_text(scenario.model_dump_json(indent=2), encoding="utf-8")
    truth_file = out_dir / "truth.json"
    t0 = time.monotonic()
    interrupted = False
    for attempt in range(1, STUB_TRIES + 1):
        base = free_port_block(scenario.swarm.vehicles)
        cfg = config_for_scenario(scenario, base, **{**(config or {}), "avoidance": avoidance})
        # torch and the GCN weights load (seconds) before the stub starts, so the GCS and
        # its .tlog hear the vehicles from their first frame, not ten vehicle seconds in
        estimator = estimator_for(cfg) if estimator is None else estimator
        proc = start_stub(scen_file, base, speed, truth_file, stub_args)
        svc = Service(cfg, sinks, estimator, log=_logged(out_dir / "gcs.log", progress))
        try:
            svc.open()
            _fly_until_done(svc, proc, scenario, speed, progress, stop or threading.Event())
            break
        except KeyboardInterrupt:  # SIGINT, or SIGTERM made one (demo): stop the stub, report what is known
            interrupted = True
            break
        except _StubDidNotStart as e:
            if attempt == STUB_TRIES:
                lines = stop_stub(proc).strip().splitlines()
                raise RunError(f"{e}: {lines[-1] if lines else 'no output'}") from None
            # most likely a port taken between our check and its bind: another block
        finally:
            svc.close(sinks=False)
            err = stop_stub(proc)
    for s in sinks:
        svc.close_sink(s)
    if not truth_file.exists():
        lines = err.strip().splitlines()
        raise RunError(f"the stub wrote no truth file {truth_file}: {lines[-1] if lines else 'no output'}")
    truth = json.loads(truth_file.read_text(encoding="utf-8"))
    report = build_report(truth, svc.record, cfg.comm_range_m, cfg.speed_mps)
    if interrupted:
        report["interrupted"] = True
    write_report(out_dir / "report.json", report)
    return RunResult(report, time.monotonic() - t0, out_dir, interrupted)


class _AppendFile:
    """A text stream that appends each write to a file and closes it again (a few hundred
    lines a flight; nothing left open when a flight ends any way)."""

    def __init__(self, path: Path) -> None:
        self.path = path

    def write(self, text: str) -> None:
        with self.path.open("a", encoding="utf-8") as f:
            f.write(text)

    def flush(self) -> None:
        pass


def _logged(path: Path, progress: Callable[[str], None] | None) -> Callable[[str], None]:
    """The GCS's log lines into ``path`` (timestamped, ``gcs.app.logline``: the flight's decision
    log, docs/RELIABILITY.md) and on to ``progress``."""
    path.write_text("", encoding="utf-8")
    lines = LogLines("antijam gcs", stream=_AppendFile(path))  # type: ignore[arg-type]

    def say(text: str) -> None:
        lines(text)
        if progress is not None:
            progress(text)

    return say


def _fly_until_done(svc: Service, proc: subprocess.Popen, scenario: Scenario, speed: float,
                    progress: Callable[[str], None] | None, stop: threading.Event) -> None:
    wall_limit = time.monotonic() + STUB_START_S + scenario.duration_s / speed * 1.5 + 10.0
    start_by = time.monotonic() + STUB_START_S
    next_note = 0.0
    while True:
        if stop.is_set():
            raise KeyboardInterrupt  # here, between ticks, not wherever a signal landed
        svc.step()
        now = time.monotonic()
        if proc.poll() is not None:
            if not svc.swarm.vehicles:
                raise _StubDidNotStart(f"the stub exited at start with status {proc.returncode}")
            raise RunError(f"the stub exited early with status {proc.returncode}")
        if not svc.swarm.vehicles and now > start_by:
            raise RunError("no vehicle heard from the stub")
        t = svc.swarm.t_s
        if svc.finished() or t >= scenario.duration_s or now > wall_limit:
            return
        if progress is not None and t >= next_note:
            next_note = t + 10.0
            progress(svc.status_line())
