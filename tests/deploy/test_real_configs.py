"""deploy/real/: every example GCS config for real vehicles validates, and the guide names each."""
from __future__ import annotations

from pathlib import Path

import pytest

from gcs.app.config import load_config

ROOT = Path(__file__).resolve().parents[2]
CONFIGS = sorted((ROOT / "deploy" / "real").glob("*.toml"))
GUIDE = (ROOT / "deploy" / "REAL-VEHICLES.md").read_text()


def test_there_is_a_config_per_kind_of_endpoint() -> None:
    assert {p.stem for p in CONFIGS} >= {"ardupilot-sitl", "px4-sitl", "mavlink-router", "serial-radios"}


@pytest.mark.parametrize("path", CONFIGS, ids=lambda p: p.name)
def test_config_validates_and_is_in_the_guide(path: Path) -> None:
    cfg = load_config(path, env={})
    assert cfg.endpoints, f"{path.name} opens no link"
    assert f"real/{path.name}" in GUIDE


def test_ardupilot_instances_follow_sitl_port_convention() -> None:
    cfg = load_config(ROOT / "deploy" / "real" / "ardupilot-sitl.toml", env={})
    assert [e.url for e in cfg.endpoints] == [f"tcp:127.0.0.1:{5760 + 10 * i}" for i in range(cfg.vehicles or 0)]
