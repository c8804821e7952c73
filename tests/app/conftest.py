"""The one paper demo the app tests share: ``antijam demo`` as a newcomer runs it, with
``antijam watch --json`` and the terminal view (under tmux at 80x24, when tmux is
there) beside it on the demo's zenoh endpoint. Flown once per session (seconds of
flight, torch loading), checked by tests/app/test_demo.py and test_first_hour.py."""
from __future__ import annotations

import os
import shlex
import shutil
import subprocess
import sys
import time
from pathlib import Path
from typing import Any

import pytest

from tests.edge.helpers import ROOT, WatchProcess, free_endpoint


class TmuxWatch:
    """``antijam watch`` in a detached tmux session of its own server (a private socket)."""

    def __init__(self, endpoint: str, cols: int = 80, rows: int = 24) -> None:
        self.socket = f"antijam-test-{os.getpid()}"
        env = f"PYTHONPATH={shlex.quote(os.environ.get('PYTHONPATH', str(ROOT)))}"
        cmd = f"env {env} {shlex.quote(sys.executable)} -m gcs.cli watch --connect {endpoint}"
        self._tmux("new-session", "-d", "-s", "watch", "-x", str(cols), "-y", str(rows), "-c", str(ROOT), cmd)

    def _tmux(self, *args: str) -> str:
        r = subprocess.run(["tmux", "-L", self.socket, *args], capture_output=True, text=True, timeout=10)
        return r.stdout

    def capture(self, joined: bool = False) -> str:
        """The screen as text; ``joined``: wrapped lines joined back (``capture-pane -J``)."""
        return self._tmux("capture-pane", "-p", "-t", "watch", *(("-J",) if joined else ()))

    def close(self) -> None:
        self._tmux("kill-server")  # our own server only: its socket is named for this process


@pytest.fixture(scope="session")
def demo(tmp_path_factory: pytest.TempPathFactory) -> dict[str, Any]:
    out = tmp_path_factory.mktemp("demo") / "run"
    ep = free_endpoint()
    watch = WatchProcess(ep)
    tmux = TmuxWatch(ep) if shutil.which("tmux") else None
    try:
        t0 = time.monotonic()
        r = subprocess.run([sys.executable, "-m", "gcs.cli", "demo", "--out", str(out), "--speed", "10", "--zenoh", ep],
                           cwd=ROOT, capture_output=True, text=True, timeout=120)
        wall_s = time.monotonic() - t0
        time.sleep(0.5)  # the view redraws 4 times a second
        screen = (tmux.capture(), tmux.capture(joined=True)) if tmux else None
    finally:
        watch_err = watch.stop()
        if tmux:
            tmux.close()
    return {"proc": r, "wall_s": wall_s, "out": out, "watch": watch.snapshot(), "watch_err": watch_err, "screen": screen}
