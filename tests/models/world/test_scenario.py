"""Scenario files: the shipped ones load, bad ones give one clear line, the schema prints."""
from __future__ import annotations

import json
from pathlib import Path

import pytest

from models.world.field import CombinedField, PaperField, SinrField, make_field
from models.world.scenario import Scenario, ScenarioError, load_scenario, parse_scenario, scenario_schema
from models.world.sinr import r50_for_tx

ROOT = Path(__file__).resolve().parents[3]


@pytest.mark.parametrize("path", sorted((ROOT / "scenarios").glob("*.toml")), ids=lambda p: p.name)
def test_shipped_scenarios_load(path: Path) -> None:
    s = load_scenario(path)
    assert s.jammers and len(make_field(s).discs()) == len(s.jammers)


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
        ("[[jammers]]\nx = 1\ny = 2\nmodel = 'laser'\nr50_m = 20\n", "jammers.0.model", "'paper' or 'sinr'"),
        ("[[jammers]]\nx = 1\ny = 2\nmodel = 'sinr'\n", "jammers.0", "exactly one of r50_m or tx_dbm"),
        ("[[jammers]]\nx = 1\ny = 2\nmodel = 'sinr'\nr50_m = 20\nA = 0.9\n", "jammers.0", "A is not a setting of a sinr"),
        ("[[jammers]]\nx = 1\ny = 2\nr_tau_m = 20\nshadow_sigma_db = 2\n", "jammers.0", "not a setting of a paper"),
        ("[[jammers]]\nx = 1\ny = 2\nmodel = 'sinr'\nr50_m = 20\nshadow_sigma_db = -1\n", "jammers.0.shadow_sigma_db",
         "greater than or equal to 0"),
        ("[[jammers]]\nx = 90000\ny = 2\nmodel = 'sinr'\nr50_m = 20\n", "(top level)", "jammer 1: the GCS link is lost"),
        ("[world.link]\npath_loss_exp = 0.5\n", "world.link.path_loss_exp", "greater than or equal to 1.5"),
        ("[world.link]\nwidth_db = 0\n", "world.link.width_db", "greater than 0"),
        ("[radio]\nreport_jam_p = 'maybe'\n", "radio.report_jam_p", "valid boolean"),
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


def test_old_files_are_paper_worlds_with_jam_p_on() -> None:
    s = load_scenario(ROOT / "scenarios" / "paper.toml")
    assert [j.model for j in s.jammers] == ["paper"] and s.radio.report_jam_p is True
    f = make_field(s)
    assert isinstance(f, PaperField) and f.discs() == [(150.0, 4.0, s.jammer_list()[0].r_tau(0.5))]


def test_sinr_jammers_resolve_their_power_and_mix_with_paper_ones() -> None:
    s = parse_scenario({"seed": 3, "jammers": [
        {"model": "sinr", "x": 150.0, "y": 4.0, "r50_m": 25.0},
        {"model": "sinr", "x": 60.0, "y": -40.0, "tx_dbm": -8.0, "shadow_sigma_db": 0.0, "shadow_corr_m": 50.0}],
        "world": {"link": {"path_loss_exp": 2.2}}, "radio": {"report_jam_p": False}})
    a, b = s.sinr_jammers()
    link = s.link_budget()
    assert link.path_loss_exp == 2.2 and s.radio.report_jam_p is False and s.jammer_list() == []
    assert r50_for_tx(a.tx_dbm, (a.x, a.y), link) == pytest.approx(25.0)
    assert (a.shadow_sigma_db, a.shadow_corr_m) == (2.0, 30.0)  # the documented defaults
    assert (b.tx_dbm, b.shadow_sigma_db, b.shadow_corr_m) == (-8.0, 0.0, 50.0)
    f = make_field(s)
    assert isinstance(f, SinrField) and f.seed == 3
    mixed = parse_scenario({"jammers": [{"x": 0.0, "y": 90.0, "r_tau_m": 10.0},
                                        {"model": "sinr", "x": 150.0, "y": 4.0, "r50_m": 25.0}]})
    m = make_field(mixed)
    assert isinstance(m, CombinedField) and len(m.discs()) == 2 and m.discs()[0] == pytest.approx((0.0, 90.0, 10.0))
