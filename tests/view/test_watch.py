"""``antijam watch``: the view's state and alerts, and the real command over real zenoh."""
from __future__ import annotations

import os
import subprocess
import sys
import time

from gcs.cli import main
from gcs.edge.fanout import Keys, ZenohSink, open_session, session_config
from gcs.edge.payloads import estimate_from, status_from, telemetry_from
from gcs.view.watch_state import WatchState, render
from tests.edge.helpers import ROOT, WatchProcess, estimate, free_endpoint, status_report, vehicle_report


def test_alerts_when_a_vehicle_is_jammed_or_lost_and_presence_changes() -> None:
    st = WatchState()
    assert st.apply(telemetry_from(vehicle_report(2, 1.0)), now=1.0) == []
    assert "degraded" in st.apply(telemetry_from(vehicle_report(2, 2.0, link="degraded", p=0.3)), now=2.0)[0]
    assert "JAMMED" in st.apply(telemetry_from(vehicle_report(2, 3.0, link="lost", p=0.8)), now=3.0)[0]
    st.apply(telemetry_from(vehicle_report(3, 3.0)), now=3.0)
    assert "LOST" in st.apply(telemetry_from(vehicle_report(3, 4.0, link="lost", p=0.1)), now=4.0)[0]
    assert st.presence("gcs", True) == ["GCS up"] and st.presence("gcs", True) == []
    st.presence("vehicle/3", True)
    assert st.presence("vehicle/3", False) == ["vehicle 3 gone (no longer live)"]
    assert st.apply(status_from(status_report(5.0, 50)), now=5.0) == []
    assert len(st.alerts) == 5


def test_the_view_shows_vehicles_estimate_and_alerts() -> None:
    st = WatchState()
    st.presence("gcs", True)
    for s in (1, 2):
        st.presence(f"vehicle/{s}", True)
        st.apply(telemetry_from(vehicle_report(s, 10.0, p=0.12)), now=10.0)
    st.apply(estimate_from(10.0, estimate(151.5, 3.5, 19.0, 4.0)), now=10.0)
    st.apply(telemetry_from(vehicle_report(2, 11.0, link="lost", p=0.9)), now=11.0)
    text = render(st, now=12.0)
    assert "GCS up" in text
    row1 = next(l for l in text.splitlines() if l.strip().startswith("1 "))
    assert "live" in row1 and "50.0" in row1 and "0.12" in row1 and "###" in row1  # x = 5 m/s * 10 s, P, progress 1/3
    row2 = next(l for l in text.splitlines() if l.strip().startswith("2 "))
    assert "LOST" in row2
    assert "x=   151.5 y=     3.5 ±4.0 m" in text and "r_tau= 19.0" in text
    assert "vehicle 2 JAMMED" in text


def test_bad_arguments_are_one_line_and_exit_2(tmp_path, capsys) -> None:
    def watch(*args: str) -> tuple[int, str]:
        rc = main(["watch", *args])
        return rc, capsys.readouterr().err

    rc, err = watch("--swarm", "a/b", "--duration", "1")
    assert rc == 2 and err.count("\n") == 1 and "swarm" in err
    rc, err = watch("--config", str(tmp_path / "missing.json5"), "--duration", "1")
    assert rc == 2 and "missing.json5" in err and err.count("\n") == 1
    rc, err = watch("--duration", "-1")
    assert rc == 2 and "--duration" in err


def test_watch_started_first_survives_the_gcs_restarting() -> None:
    ep = free_endpoint()
    keys = Keys()
    watch = WatchProcess(ep)
    try:
        time.sleep(1.0)  # the watcher is up, alone
        with ZenohSink(listen=ep, telemetry_hz=10.0) as sink:
            deadline = time.monotonic() + 30.0
            k = 0
            while time.monotonic() < deadline:
                k += 1
                for s in (1, 2, 3):
                    sink.on_telemetry(vehicle_report(s, 0.1 * k))
                first = watch.wait_for(lambda ls: sum(l["key"] == keys.telemetry(1) for l in ls) >= 3, 0.05)
                if sum(l["key"] == keys.telemetry(1) for l in first) >= 3:
                    break
        assert sum(l["key"] == keys.telemetry(1) for l in first) >= 3
        watch.wait_for(lambda ls: any(l.get("alive") is False and l["key"] == keys.alive_gcs for l in ls), 15)
        with ZenohSink(listen=ep, telemetry_hz=10.0) as sink:  # the GCS again, same endpoint
            sink.on_telemetry(vehicle_report(1, 100.0))
            sink.on_estimate(100.0, estimate())
            # estimate and telemetry go out at their own rates: wait for both before the GCS leaves
            lines = watch.wait_for(lambda ls: all(
                any(l.get("payload", {}).get("t") == 100.0 and l["key"] == key for l in ls)
                for key in (keys.estimate, keys.telemetry(1))), 15)
    finally:
        err = watch.stop()
    assert watch.proc.returncode in (0, -2, 130), err
    gcs_events = [l["alive"] for l in lines if l["key"] == keys.alive_gcs]
    assert gcs_events[:3] == [True, False, True]
    assert any(l["key"] == keys.telemetry(1) and l["payload"]["t"] == 100.0 for l in lines)


def test_bad_payloads_are_reported_and_the_watch_goes_on() -> None:
    ep = free_endpoint()
    keys = Keys()
    # a foreign publisher on our keys: one bad document, then a good one
    rogue = open_session(session_config(listen=ep), "rogue")
    watch = WatchProcess(ep)
    token = rogue.liveliness().declare_token(keys.alive_gcs)
    try:
        assert watch.wait_for(lambda ls: any(l["key"] == keys.alive_gcs for l in ls), 20)  # connected
        rogue.put(keys.telemetry(9), b'{"schema": "antijam/telemetry/1", "t": "soon"}')
        rogue.put(keys.telemetry(5), telemetry_from(vehicle_report(5, 1.0)).to_json())
        lines = watch.wait_for(lambda ls: any(l["key"] == keys.telemetry(5) for l in ls), 10)
    finally:
        err = watch.stop()
        token.undeclare()
        rogue.close()
    assert [l["key"] for l in lines if l["via"] != "liveliness"] == [keys.telemetry(5)]
    assert err.startswith(f"antijam watch: {keys.telemetry(9)}: t: ") and err.count("\n") == 1


def test_the_terminal_view_draws_what_the_gcs_publishes() -> None:
    ep = free_endpoint()
    with ZenohSink(listen=ep, telemetry_hz=20.0) as sink:
        proc = subprocess.Popen([sys.executable, "-m", "gcs.cli", "watch", "--connect", ep, "--duration", "2"],
                                cwd=ROOT, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
        try:
            t0 = time.monotonic()
            while proc.poll() is None and time.monotonic() < t0 + 15.0:  # publish until the view exits
                t = time.monotonic() - t0
                for s in range(1, 7):
                    sink.on_telemetry(vehicle_report(s, t))
                sink.on_estimate(t, estimate(148.0, 5.0, 20.0, 3.0))
                time.sleep(0.05)
            out, err = proc.communicate(timeout=15)
        finally:
            if proc.poll() is None:
                os.kill(proc.pid, 9)
                proc.wait(timeout=5)
    assert proc.returncode == 0, err
    last = out.split("\x1b[H\x1b[2J")[-1]
    assert "GCS up" in last and "jammer 1: x=   148.0" in last
    rows = [l for l in last.splitlines() if l[:5].strip().isdigit()]
    assert [int(l[:5]) for l in rows] == [1, 2, 3, 4, 5, 6] and all("live" in l for l in rows)


def test_a_flickering_link_gives_one_alert_not_one_a_second() -> None:
    """Issue 18: links flipped "degraded" / "link back ok" about every second."""
    st = WatchState()
    said = st.apply(telemetry_from(vehicle_report(4, 0.0)), now=0.0)
    for k in range(1, 20):  # degraded and ok in turns, a second each
        link = "degraded" if k % 2 else "ok"
        said += st.apply(telemetry_from(vehicle_report(4, float(k), link=link, p=0.3)), now=float(k))
    assert len(said) == 1 and "degraded" in said[0], said
    for k in range(20, 30):  # ok for ten seconds: said once, after LINK_OK_HOLD_S
        said += st.apply(telemetry_from(vehicle_report(4, float(k))), now=float(k))
    assert len(said) == 2 and "link back ok" in said[1], said
    assert "JAMMED" in st.apply(telemetry_from(vehicle_report(4, 31.0, link="lost", p=0.9)), now=31.0)[0]


def test_the_view_fits_80x24_with_hold_target_and_the_header_on_top() -> None:
    from dataclasses import replace

    st = WatchState()
    st.presence("gcs", True)
    for s in range(1, 7):
        st.presence(f"vehicle/{s}", True)
        st.apply(telemetry_from(vehicle_report(s, 123.4, link="degraded", p=0.31)), now=1000.0)
    st.apply(estimate_from(10.0, estimate(151.5, 3.5, 19.0, 4.0)), now=10.0)
    report = replace(status_report(123.4, 4567), held=True, target=(312.0, -40.0), alerts=[f"alert {i} " + "x" * 90 for i in range(12)])
    st.apply(status_from(report), now=1000.0)
    text = render(st, now=1234.5)
    lines = text.splitlines()
    assert len(lines) <= 23 and all(len(l) < 80 for l in lines), [len(l) for l in lines]
    assert lines[0].startswith("antijam watch") and "GCS up" in lines[0]
    assert "HOLD" in lines[1] and "target (312, -40) m" in lines[1]
    assert sum(1 for l in lines if l[:5].strip().isdigit()) == 6
    assert "alert 11" in text  # the newest alerts are the ones kept
    many = WatchState()
    for s in range(1, 40):
        many.apply(telemetry_from(vehicle_report(s, 1.0)), now=1.0)
    small = render(many, now=2.0).splitlines()
    assert len(small) <= 23 and any("more vehicle" in l for l in small)
