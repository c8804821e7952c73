"""SIGTERM to ``antijam demo`` (issue 13 item 16): before, no report.json, and the stub
orphaned (parent 1). Now it is handled as SIGINT: the stub is stopped, what is known written."""
from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import threading
import time
from pathlib import Path

from tests.edge.helpers import ROOT, alive, children


def test_sigterm_stops_the_stub_and_writes_the_report(tmp_path: Path) -> None:
    out = tmp_path / "run"
    proc = subprocess.Popen([sys.executable, "-m", "gcs.cli", "demo", "--speed", "5", "--no-zenoh", "--out", str(out)],
                            cwd=ROOT, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True,
                            env=dict(os.environ, PYTHONUNBUFFERED="1"))
    seen = threading.Event()
    lines: list[str] = []

    def read() -> None:
        assert proc.stdout is not None
        for line in proc.stdout:
            lines.append(line)
            if "found vehicle" in line:
                seen.set()

    reader = threading.Thread(target=read, daemon=True)
    reader.start()
    try:
        assert seen.wait(90), "".join(lines)
        stubs = children(proc.pid)
        assert stubs, "the stub is not a child of the demo"
        proc.send_signal(signal.SIGTERM)
        try:
            rc = proc.wait(60)
        except subprocess.TimeoutExpired:
            raise AssertionError("no exit 60 s after SIGTERM; its output:\n" + "".join(lines[-40:])) from None
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait(10)
    reader.join(5)
    assert rc == 130, (rc, "".join(lines[-40:]))
    report = json.loads((out / "report.json").read_text())
    assert report["interrupted"] is True and report["vehicles"] == 6
    deadline = time.monotonic() + 10
    while any(alive(p) for p in stubs) and time.monotonic() < deadline:
        time.sleep(0.1)
    assert not any(alive(p) for p in stubs), "the stub outlived the demo"
