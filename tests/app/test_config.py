"""The GCS config file: defaults, the shipped examples, env overrides, one-line errors."""
from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import pytest

from gcs.app.config import ConfigError, GcsConfig, config_for_scenario, load_config, parse_config
from models.world.scenario import Scenario

ROOT = Path(__file__).resolve().parents[2]


def test_defaults_match_the_paper() -> None:
    cfg = parse_config({}, env={})
    assert cfg.loop_hz == 2.0 and cfg.p_tau == 0.5 and cfg.comm_range_m == 20.0
    assert cfg.avoidance is True and cfg.swarm == "default"
    assert cfg.zenoh.listen == ["tcp/127.0.0.1:7447"] and cfg.zenoh.mode == "peer"


@pytest.mark.parametrize("name", ["stub.toml", "router.toml"])
def test_shipped_examples_load(name: str) -> None:
    cfg = load_config(ROOT / "deploy" / "gcs" / name, env={})
    assert cfg.endpoints and all(e.url for e in cfg.endpoints)


def test_stub_example_points_at_the_default_stub_ports() -> None:
    cfg = load_config(ROOT / "deploy" / "gcs" / "stub.toml", env={})
    assert [e.url for e in cfg.endpoints] == [f"udpout:127.0.0.1:{14540 + i}" for i in range(6)]


def test_env_overrides_top_level_nested_and_lists() -> None:
    env = {
        "ANTIJAM_GCS_LOOP_HZ": "4",
        "ANTIJAM_GCS_ZENOH__MODE": "client",
        "ANTIJAM_GCS_ENDPOINTS": '["udpout:10.0.0.5:14550", "tcp:127.0.0.1:5760"]',
        "ANTIJAM_GCS_AVOIDANCE": "false",
        "UNRELATED": "x",
    }
    cfg = parse_config({"loop_hz": 1.0}, env=env)
    assert cfg.loop_hz == 4.0
    assert cfg.zenoh.mode == "client"
    assert [e.url for e in cfg.endpoints] == ["udpout:10.0.0.5:14550", "tcp:127.0.0.1:5760"]
    assert cfg.avoidance is False


def test_unknown_key_is_rejected_with_its_name(tmp_path: Path) -> None:
    f = tmp_path / "bad.toml"
    f.write_text('swarm = "a"\nloop_hzz = 3\n')
    with pytest.raises(ConfigError) as e:
        load_config(f, env={})
    msg = str(e.value)
    assert "loop_hzz" in msg and "unknown key" in msg and str(f) in msg and "\n" not in msg


def test_bad_value_names_the_nested_field(tmp_path: Path) -> None:
    f = tmp_path / "bad.toml"
    f.write_text('[[endpoints]]\nurl = "carrier-pigeon:1"\n')
    with pytest.raises(ConfigError, match=r"endpoints\.0\.url"):
        load_config(f, env={})


def test_bad_env_value_names_the_variable() -> None:
    with pytest.raises(ConfigError, match="ANTIJAM_GCS_LOOP_HZ"):
        parse_config({}, env={"ANTIJAM_GCS_LOOP_HZ": "-1"})


def test_unknown_env_field_is_rejected() -> None:
    with pytest.raises(ConfigError, match="unknown key"):
        parse_config({}, env={"ANTIJAM_GCS_LOOPHZ": "3"})


def test_scenario_config_has_one_endpoint_per_vehicle_and_no_jammer() -> None:
    cfg = config_for_scenario(Scenario(), base_port=20000)
    assert isinstance(cfg, GcsConfig)
    assert [e.url for e in cfg.endpoints] == [f"udpout:127.0.0.1:{20000 + i}" for i in range(6)]
    dumped = cfg.model_dump()
    assert "jammers" not in dumped and "0.966" not in cfg.model_dump_json()


def test_cli_bad_config_is_one_line_exit_2(tmp_path: Path) -> None:
    f = tmp_path / "bad.toml"
    f.write_text("loop_hz = 'fast'\n")
    r = subprocess.run(
        [sys.executable, "-m", "gcs.cli", "gcs", "--config", str(f)],
        capture_output=True, text=True, timeout=60, cwd=ROOT,
    )
    assert r.returncode == 2, r.stderr
    lines = r.stderr.strip().splitlines()
    assert len(lines) == 1 and "loop_hz" in lines[0]


def test_an_inverted_geofence_is_one_config_error_line() -> None:
    import pytest

    from gcs.app.config import ConfigError, parse_config

    with pytest.raises(ConfigError) as e:
        parse_config({"geofence": {"min_x": 100.0, "max_x": -100.0}}, env={})
    assert str(e.value) == "<config>: geofence: min_x (100) must be less than max_x (-100)"
    with pytest.raises(ConfigError, match="min_y"):
        parse_config({"geofence": {"min_y": 5.0, "max_y": 5.0}}, env={})


# Issue 13 item 14: each of these was accepted (or gave a traceback) before the bounds.
UNSAFE_CONFIG = [
    ({"home": {"alt_m": float("nan")}}, "home.alt_m"),
    ({"home": {"alt_m": -50.0}}, "home.alt_m"),
    ({"home": {"alt_m": 1e6}}, "home.alt_m"),
    ({"home": {"lat": 90.0}}, "home.lat"),
    ({"target": {"x": float("nan"), "y": 0.0}}, "target.x"),
    ({"target": {"x": float("inf"), "y": 0.0}}, "target.x"),
    ({"margin_m": float("inf")}, "margin_m"),
    ({"heartbeat_timeout_s": float("inf")}, "heartbeat_timeout_s"),
    ({"home": {"alt_m": 150.0}, "geofence": {"max_alt_m": 120.0}}, "geofence.max_alt_m"),
]


@pytest.mark.parametrize(("data", "named"), UNSAFE_CONFIG)
def test_unsafe_config_values_are_one_line_errors(data: dict, named: str) -> None:
    with pytest.raises(ConfigError) as e:
        parse_config(data, "gcs.toml", env={})
    msg = str(e.value)
    assert msg.startswith("gcs.toml: ") and named in msg and "\n" not in msg, msg


UNSAFE_SCENARIO = [
    ({"seed": -1}, "seed"),
    ({"jammers": [{"x": 150.0, "y": 4.0, "r_tau_m": 1e308}]}, "jammers.0.r_tau_m"),
    ({"jammers": [{"x": float("nan"), "y": 4.0, "A": 0.9}]}, "jammers.0.x"),
    ({"home": {"alt_m": float("nan")}}, "home.alt_m"),
    ({"duration_s": float("inf")}, "duration_s"),
    ({"target": {"x": float("inf"), "y": 0.0}}, "target.x"),
]


@pytest.mark.parametrize(("data", "named"), UNSAFE_SCENARIO)
def test_unsafe_scenario_values_are_one_line_errors(data: dict, named: str) -> None:
    from models.world.scenario import ScenarioError, parse_scenario

    with pytest.raises(ScenarioError) as e:
        parse_scenario(data, "s.toml")
    assert str(e.value).startswith(f"s.toml: {named}: "), str(e.value)


def test_altitude_layers_stay_under_the_ceiling_and_each_sysid_has_its_own() -> None:
    from gcs.app.assembly import make_station
    st = make_station(GcsConfig()).settings  # 8 layers 3 m apart from home.alt_m (30 m)
    assert [st.alt_of(s) for s in (1, 2, 6, 8, 9)] == [30.0, 33.0, 45.0, 51.0, 30.0]  # sysid 9 shares 1's layer
    assert make_station(GcsConfig(altitude_layers=1)).settings.alt_of(6) == 30.0  # one layer: all at home.alt_m
    with pytest.raises(ValueError, match=r"top altitude layer .*= 51 m\) is above geofence.max_alt_m \(40 m\)"):
        GcsConfig(geofence={"min_x": -10, "max_x": 10, "min_y": -10, "max_y": 10, "max_alt_m": 40})
