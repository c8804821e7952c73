"""deploy/container/: what can be checked without a container engine.

The compose file parses; every service runs a real antijam command with valid
arguments; every config it mounts exists and validates; the Dockerfile copies what
exists and pins torch as pyproject does.
"""
from __future__ import annotations

import re
from pathlib import Path

import pytest
import yaml
import zenoh

from gcs.app.config import load_config
from models.world.scenario import load_scenario
from tests.deploy.helpers import check_antijam_argv

ROOT = Path(__file__).resolve().parents[2]
HERE = ROOT / "deploy" / "container"
COMPOSE = yaml.safe_load((HERE / "compose.yaml").read_text())
SERVICES = COMPOSE["services"]


def _mounts(service: dict) -> dict[str, Path]:
    """container path -> host path of each bind mount (relative to the compose file)."""
    out = {}
    for v in service.get("volumes", []):
        host, inside = v.split(":")[:2]
        out[inside] = (HERE / host).resolve()
    return out


def test_compose_brings_up_router_stub_gcs_and_watch() -> None:
    assert {"router", "sitl", "gcs", "watch"} <= set(SERVICES)


@pytest.mark.parametrize("name", sorted(SERVICES))
def test_service_command_is_real_with_valid_arguments(name: str) -> None:
    check_antijam_argv(SERVICES[name]["command"])


@pytest.mark.parametrize("name", sorted(SERVICES))
def test_every_mounted_config_exists_and_validates(name: str) -> None:
    service = SERVICES[name]
    mounts = _mounts(service)
    assert all(p.exists() for p in mounts.values()), mounts
    for arg in service["command"]:
        if not arg.startswith("/etc/antijam/"):
            continue
        host = mounts["/etc/antijam"] / arg.removeprefix("/etc/antijam/")
        assert host.is_file(), f"{name}: {arg} is not in {mounts['/etc/antijam']}"
        if host.suffix == ".toml" and "scenario" in host.name:
            load_scenario(host)
        elif host.suffix == ".toml":
            load_config(host, env={})
        elif host.suffix == ".json5":
            zenoh.Config.from_file(str(host))


def test_dockerfile_copies_what_exists_and_pins_cpu_torch() -> None:
    text = (HERE / "Dockerfile").read_text()
    for src in re.findall(r"^COPY (\S+)", text, flags=re.M):
        assert (ROOT / src).exists(), f"Dockerfile copies {src}, which does not exist"
    pin = re.search(r'"torch>=2\.3,<2\.14"', (ROOT / "pyproject.toml").read_text())
    assert pin and pin.group(0) in text and "whl/cpu" in text
