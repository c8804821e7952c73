"""Start-up that cannot be made is one line and exit 2, never a traceback or a hang
(issue 13 item 13), and a bare ``antijam gcs`` talks to the stub's default ports (issue 18)."""
from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import pytest

import gcs.app.assembly as assembly
from gcs.cli import main
from tests.edge.helpers import ROOT, free_endpoint


def test_a_duplicate_endpoint_with_zenoh_on_is_one_line_and_the_process_ends(tmp_path: Path) -> None:
    """Before: a LinkError traceback, then a hang (the zenoh session left open) that
    ignored SIGTERM and SIGINT."""
    cfg = tmp_path / "gcs.toml"
    cfg.write_text('endpoints = [{url = "udpout:127.0.0.1:29011"}, {url = "udpout:127.0.0.1:29011"}]\n'
                   f'[zenoh]\nlisten = ["{free_endpoint()}"]\n')
    r = subprocess.run([sys.executable, "-m", "gcs.cli", "gcs", "--config", str(cfg), "--quiet"],
                       cwd=ROOT, capture_output=True, text=True, timeout=60)
    assert r.returncode == 2, r.stderr
    assert r.stderr.strip().splitlines() == ["antijam gcs: error: endpoint udpout:127.0.0.1:29011: listed twice"]


def _raising(exc: Exception):
    def run_daemon(cfg, **kw):
        raise exc
    return run_daemon


@pytest.mark.parametrize("make", [
    lambda: __import__("gcs.edge.link", fromlist=["LinkError"]).LinkError("endpoint /dev/ttyNOPE: cannot open /dev/ttyNOPE: no such device"),
    lambda: __import__("gcs.edge.tlog", fromlist=["TlogError"]).TlogError("x.tlog: cannot write the telemetry log: Permission denied"),
    lambda: __import__("gcs.edge.fanout", fromlist=["FanoutError"]).FanoutError("cannot open zenoh session: address in use"),
    lambda: __import__("gcs.edge.operator_request", fromlist=["OperatorError"]).OperatorError("command log /x: Permission denied"),
])
def test_each_start_up_failure_is_one_line_exit_2(make, tmp_path: Path, monkeypatch, capsys) -> None:
    exc = make()
    monkeypatch.setattr(assembly, "run_daemon", _raising(exc))
    assert main(["gcs", "--quiet"]) == 2
    assert capsys.readouterr().err == f"antijam gcs: error: {exc}\n"


def test_a_bare_gcs_talks_to_the_stubs_default_ports(monkeypatch, capsys) -> None:
    seen = {}

    def run_daemon(cfg, **kw):
        seen["urls"] = [e.url for e in cfg.endpoints]
        return 0

    monkeypatch.setattr(assembly, "run_daemon", run_daemon)
    monkeypatch.delenv("ANTIJAM_GCS_ENDPOINTS", raising=False)
    assert main(["gcs"]) == 0
    assert seen["urls"] == [f"udpout:127.0.0.1:{14540 + i}" for i in range(6)]
    assert "SITL stub's default ports" in capsys.readouterr().out


@pytest.mark.parametrize("value", ["inf", "1e300", "nan"])
def test_command_timeout_out_of_range_is_one_line(value: str, capsys) -> None:
    """Before: ``--timeout inf`` and ``1e300`` gave a traceback (zenoh's timeout overflowed)."""
    assert main(["command", "hold", "--timeout", value]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "--timeout" in err, err
