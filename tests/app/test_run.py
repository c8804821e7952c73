"""``gcs.app.run.fly``: a port taken between the free-port check and the stub's bind is survived."""
from __future__ import annotations

import socket
from pathlib import Path

import pytest

from gcs.app import run
from models.world.scenario import Scenario


def test_a_stub_that_cannot_bind_is_started_again_on_other_ports(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    taken = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    taken.bind(("127.0.0.1", 0))
    blocks = [taken.getsockname()[1]]  # the first block handed out starts on a bound port
    real = run.free_port_block
    monkeypatch.setattr(run, "free_port_block", lambda n: blocks.pop() if blocks else real(n))
    try:
        res = run.fly(Scenario(duration_s=8.0, swarm={"vehicles": 2}), tmp_path, speed=15.0)
    finally:
        taken.close()
    assert not blocks  # the taken block was tried
    assert res.report["vehicles"] == 2 and (tmp_path / "report.json").exists()
