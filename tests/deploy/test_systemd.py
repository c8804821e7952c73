"""deploy/systemd/: units that systemd accepts, each running a real antijam command."""
from __future__ import annotations

import shutil
import subprocess
from pathlib import Path

import pytest

from tests.deploy.helpers import ANTIJAM, check_antijam_argv

ROOT = Path(__file__).resolve().parents[2]
UNITS = sorted((ROOT / "deploy" / "systemd").glob("*.service"))
INSTALLED = "/opt/antijam/.venv/bin/antijam"


def _exec_start(unit: Path) -> list[str]:
    line = next(l for l in unit.read_text().splitlines() if l.startswith("ExecStart="))
    return line.removeprefix("ExecStart=").split()


@pytest.mark.skipif(shutil.which("systemd-analyze") is None, reason="systemd-analyze not installed")
@pytest.mark.parametrize("unit", UNITS, ids=lambda p: p.name)
def test_unit_verifies(unit: Path, tmp_path: Path) -> None:
    # verify checks that ExecStart exists: point it at this checkout's console script.
    copy = tmp_path / unit.name
    copy.write_text(unit.read_text().replace(INSTALLED, ANTIJAM))
    r = subprocess.run(["systemd-analyze", "verify", str(copy)], capture_output=True, text=True, timeout=60)
    problems = [l for l in (r.stdout + r.stderr).splitlines() if unit.name in l]
    assert r.returncode == 0 and not problems, problems


@pytest.mark.parametrize("unit", UNITS, ids=lambda p: p.name)
def test_unit_runs_an_antijam_command_with_restart_and_user(unit: Path) -> None:
    text = unit.read_text()
    argv = _exec_start(unit)
    assert argv[0] == INSTALLED
    check_antijam_argv(argv[1:])
    assert "Restart=on-failure" in text and "User=antijam" in text
