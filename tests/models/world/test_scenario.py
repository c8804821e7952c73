"""Scenario files: the shipped ones load, bad ones give one clear line, the schema prints."""
from __future__ import annotations

import json
from pathlib import Path

import pytest

from models.world.scenario import Scenario, ScenarioError, load_scenario, scenario_schema

ROOT = Path(__file__).resolve().parents[3]


@pytest.mark.parametrize("path", sorted((ROOT / "scenarios").glob("*.toml")), ids=lambda p: p.name)
def test_shipped_scenarios_load(path: Path) -> None:
    s = load_scenario(path)
    assert s.jammer_list()


def test_paper_scenario_equals_defaults() -> None:
    s = load_scenario(ROOT / "scenarios" / "paper.toml")
    assert s == Scenario()
    assert s.jammer_list()[0].r_tau(s.world.p_tau) == pytest.approx(20.04, abs=0.01)


def test_json_accepted(tmp_path: Path) -> None:
    f = tmp_path / "s.json"
    f.write_text(json.dumps({"jammers": [{"x": 1, "y": 2, "r_tau_m": 12}], "swarm": {"vehicles": 3}}))
    s = load_scenario(f)
    assert s.swarm.vehicles == 3
    assert s.jammer_list()[0].r_tau(0.5) == pytest.approx(12.0)


@pytest.mark.parametrize(
    "text, field, reason",
    [
        ("sede = 7\n", "sede", "unknown key"),
        ("[swarm]\nvehicles = 0\n", "swarm.vehicles", "greater than or equal to 1"),
        ("[[jammers]]\nx = 1\ny = 2\n", "jammers.0", "exactly one of A or r_tau_m"),
        ("[[jammers]]\nx = 1\ny = 2\nA = 1.5\n", "jammers.0.A", "less than 1"),
        ("[world]\np_tau = 'high'\n", "world.p_tau", "valid number"),
        ("[swarm]\nformation = 'blob'\n", "swarm.formation", "triangle"),
    ],
)
def test_bad_file_one_line_naming_field(tmp_path: Path, text: str, field: str, reason: str) -> None:
    f = tmp_path / "bad.toml"
    f.write_text(text)
    with pytest.raises(ScenarioError) as e:
        load_scenario(f)
    msg = str(e.value)
    assert "\n" not in msg
    assert msg.startswith(f"{f}: {field}:")
    assert reason in msg


def test_truncated_and_missing_files(tmp_path: Path) -> None:
    f = tmp_path / "cut.toml"
    f.write_text((ROOT / "scenarios" / "paper.toml").read_text()[:200] + "[[jamm")
    with pytest.raises(ScenarioError, match="not valid TOML"):
        load_scenario(f)
    with pytest.raises(ScenarioError, match="cannot read"):
        load_scenario(tmp_path / "nope.toml")


def test_schema_is_json_schema_forbidding_extra_keys() -> None:
    schema = json.loads(scenario_schema())
    assert schema["additionalProperties"] is False
    assert {"seed", "duration_s", "home", "world", "jammers", "swarm", "target"} <= set(schema["properties"])
