"""The hostile-link run: the paper scenario flown with ``require_signing`` while a second process
sprays forged and replayed frames at every GCS link (issue 13).

    sudo python -m tests.reliability.hostile --speed 10      # root: the sprayer's raw sockets

The stub and the GCS share a swarm key and both require signing; ``tests/reliability/spray.py``
(its own process) forges unsigned RADIO_STATUS/RADIO with jumping sequence numbers,
positions for the known sysids with another boot time, frames signed with another key and
a future timestamp, and replays captured genuine frames on their own link and the next
vehicle's, all from the stub's own address. It prints one line: vehicles at the target,
vehicles jammed, frames sprayed and refused, and how far each vehicle's P strayed from its
true value (in units of the measurement's noise). The pass rule (``passed``): 6/6 reach,
none jammed, every sprayed frame refused and no genuine one, every vehicle's P within
its noise.
"""
from __future__ import annotations

import argparse
import json
import math
import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path
from typing import Any

from gcs.app.run import fly
from models.world.scenario import load_scenario
from tests.edge.helpers import ROOT
from tests.reliability.helpers import KEY_HEX

SPRAY_HZ = 40.0  # rounds a second; each round is 4 forged frames per link, plus replays
SPRAY_SIM_S = 40.0  # the spray lasts this many simulated seconds (the approach to the jammer), then stops
# P within this many standard deviations of the measurement noise, plus a lag allowance
# (the truth file is written once a simulated second; P changes meanwhile as they fly).
P_SIGMAS = 4.0
P_LAG = 0.05
REFUSED = ("unsigned", "bad_signature", "replayed")


class PWatch:
    """A sink that compares each vehicle's measured P with the stub's truth, once a status tick,
    and starts the sprayer (``start``) at the first one: the links are open then."""

    def __init__(self, truth: Path, window_packets: int, start: Any) -> None:
        self.truth, self.n, self.start = truth, max(window_packets, 1), start
        self.p: dict[int, float] = {}
        self.worst: dict[int, float] = {}  # sysid -> largest |P - P_true| / tolerance seen

    def tolerance(self, p_true: float) -> float:
        return P_SIGMAS * math.sqrt(max(p_true * (1 - p_true), 0.01) / self.n) + P_LAG

    def on_telemetry(self, r: Any) -> None:
        self.p[r.sysid] = r.p

    def on_status(self, s: Any) -> None:
        if self.start is not None:
            self.start, start = None, self.start
            start()
        try:
            truth = json.loads(self.truth.read_text(encoding="utf-8"))["vehicles"]
        except (OSError, ValueError, KeyError):
            return
        for k, v in truth.items():
            s_id = int(k)
            if s_id in self.p:
                err = abs(self.p[s_id] - float(v["p"])) / self.tolerance(float(v["p"]))
                self.worst[s_id] = max(self.worst.get(s_id, 0.0), err)

    def on_estimate(self, t: float, e: Any) -> None: ...

    def on_plan(self, p: Any) -> None: ...

    def on_mavlink(self, raw: bytes, wall: float, outgoing: bool) -> None: ...

    def close(self) -> None: ...


def hostile_run(speed: float, tmp: Path, say: Any = print) -> dict[str, Any]:
    """Fly the paper scenario under spray; the figures of the run (module docstring)."""
    import gcs.app.run as run_mod

    sc = load_scenario(ROOT / "scenarios" / "paper.toml")
    key = tmp / "swarm.key"
    key.write_text(KEY_HEX + "\n", encoding="ascii")
    key.chmod(0o600)
    spray_out, bases, services, spray = tmp / "spray.json", [], [], []

    def start() -> None:
        spray.append(subprocess.Popen([sys.executable, str(ROOT / "tests/reliability/spray.py"), str(bases[-1]),
                                       str(sc.swarm.vehicles), str(SPRAY_SIM_S / speed), str(SPRAY_HZ), str(spray_out)],
                                      cwd=ROOT, start_new_session=True))

    class Watched(run_mod.Service):  # type: ignore[misc,valid-type]
        def __init__(self, *a: Any, **kw: Any) -> None:
            super().__init__(*a, **kw)
            services.append(self)

    def remembered(n: int) -> int:
        bases.append(real_ports(n))
        return bases[-1]

    watch = PWatch(tmp / "truth.json", sc.radio.window_packets, start)
    real_ports, real_service = run_mod.free_port_block, run_mod.Service
    run_mod.free_port_block, run_mod.Service = remembered, Watched
    try:
        res = fly(sc, tmp, speed, sinks=(watch,), progress=say,
                  stub_args=("--signing-key-file", str(key), "--require-signing"),
                  config={"signing_key_file": str(key), "require_signing": True})
    finally:
        run_mod.free_port_block, run_mod.Service = real_ports, real_service
        for p in spray:
            try:
                p.wait(SPRAY_SIM_S / speed + 30.0)
            except subprocess.TimeoutExpired:
                os.killpg(p.pid, 9)
    return _figures(res.report, watch, services[-1].links.counters(), spray_out)


def _figures(report: dict[str, Any], watch: PWatch, counters: dict[str, int], spray_out: Path) -> dict[str, Any]:
    sent = json.loads(spray_out.read_text())["sent"] if spray_out.exists() else {}
    n_sent = sum(sent.values())
    refused = sum(counters.get(k, 0) for k in REFUSED)
    n = int(report.get("vehicles", 0))
    reached, jammed = len(report.get("reached", [])), list(report.get("jammed", []))
    worst = max(watch.worst.values(), default=float("inf"))
    row = {"reached": f"{reached}/{n}", "jammed": len(jammed), "sprayed": n_sent, "refused": refused,
           "unsigned_allowed": counters.get("unsigned_allowed", 0), "good_signature": counters.get("good_signature", 0),
           "worst_P_error_x_tolerance": round(worst, 2), "sent_by_kind": sent}
    row["passed"] = (reached == n == 6 and not jammed and n_sent > 0 and refused == n_sent
                     and worst <= 1.0)
    return row


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--speed", type=float, default=10.0)
    args = ap.parse_args()
    if os.geteuid() != 0:
        print("hostile-link run: needs root (the sprayer's raw sockets)", file=sys.stderr)
        return 2
    with tempfile.TemporaryDirectory() as d:
        t0 = time.monotonic()
        row = hostile_run(args.speed, Path(d))
        print(f"hostile-link run at x{args.speed:g}: reached {row['reached']}, jammed {row['jammed']}, "
              f"sprayed {row['sprayed']} frames {row['sent_by_kind']}, refused {row['refused']}, "
              f"worst P error {row['worst_P_error_x_tolerance']} x its tolerance; "
              f"{'PASSED' if row['passed'] else 'FAILED'} ({time.monotonic() - t0:.0f} s wall)")
    return 0 if row["passed"] else 1


if __name__ == "__main__":
    sys.exit(main())
