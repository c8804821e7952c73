"""ZenohSink over real zenoh sessions on loopback: rates, queryable, liveliness, never blocking."""
from __future__ import annotations

import os
import signal
import statistics
import threading
import time
from pathlib import Path

import pytest
import zenoh

from gcs.edge.fanout import FanoutError, Keys, ZenohSink, open_session, session_config
from gcs.edge.payloads import EstimatePayload, Plan, Status, Telemetry, parse_payload, to_document
from tests.edge.helpers import WatchProcess, estimate, free_endpoint, plan_report, status_report, vehicle_report

VEHICLES = range(1, 7)


def _feed(sink: ZenohSink, seconds: float, hz: float = 20.0, t0: float = 0.0, lost: set[int] = frozenset()) -> float:
    """Drive the sink as the control loop would: every vehicle at ``hz``; return the last t."""
    start = time.monotonic()
    t = t0
    while time.monotonic() - start < seconds:
        t = t0 + time.monotonic() - start
        for s in VEHICLES:
            sink.on_telemetry(vehicle_report(s, t, link="lost" if s in lost else "ok", p=0.7 if s in lost else 0.05))
        sink.on_estimate(t, estimate(150.0 - t))
        sink.on_status(status_report(t, int(t * hz), lost=sorted(lost)))
        time.sleep(1.0 / hz)
    return t


def test_six_vehicles_reach_a_subscriber_process_at_the_configured_rate() -> None:
    ep = free_endpoint()
    sink = ZenohSink(listen=ep, telemetry_hz=5.0, estimate_hz=2.0, status_hz=1.0)
    watch = WatchProcess(ep)
    try:
        assert watch.wait_for(lambda ls: any(l.get("key", "").endswith("alive/gcs") for l in ls), 30)
        for s in VEHICLES:
            sink.on_plan(plan_report(s, 0.0))
        _feed(sink, 3.0)  # 15 telemetry samples a vehicle at the configured 5 Hz
        lines = watch.wait_for(lambda ls: False, 0.5)
    finally:
        sink.close()
        err = watch.stop()
    assert not watch.bad and "error" not in err, err
    subs = [l for l in lines if l["via"] == "sub"]
    for l in subs:  # every payload validates against the models, again, here
        assert to_document(parse_payload(l["key"], __import__("json").dumps(l["payload"]).encode())) == l["payload"]
    keys = Keys()
    for s in VEHICLES:
        times = [l["_rx"] for l in subs if l["key"] == keys.telemetry(s)]
        assert len(times) >= 10, (s, len(times))
        hz = (len(times) - 1) / (times[-1] - times[0])
        assert 3.5 < hz < 6.5, (s, hz)  # configured 5 Hz, fed at 20 Hz
        assert any(l["key"] == keys.plan(s) for l in subs)
    estimates = [l for l in subs if l["key"] == keys.estimate]
    assert 4 <= len(estimates) <= 11 and estimates[-1]["payload"]["jammers"][0]["r_tau_m"] == 20.0
    status = [l["payload"] for l in subs if l["key"] == keys.status]
    assert status and status[-1]["fanout"]["published"] > 60
    alive = {l["key"] for l in lines if l["via"] == "liveliness" and l["alive"]}
    assert alive >= {keys.alive_gcs} | {keys.alive_vehicle(s) for s in VEHICLES}


def _client(ep: str) -> zenoh.Session:
    return open_session(session_config(connect=ep), "test client")


def _keys_held(ep: str) -> list[str]:
    """The keys a late client at ``ep`` gets from one get of everything, after 0.3 s to connect."""
    session = _client(ep)
    try:
        time.sleep(0.3)
        return [str(r.ok.key_expr) for r in session.get(Keys().all, timeout=2.0) if r.ok]
    finally:
        session.close()


def test_a_late_joiner_gets_the_latest_of_every_key_at_once() -> None:
    ep = free_endpoint()
    keys = Keys("late")
    with ZenohSink(swarm="late", listen=ep, telemetry_hz=50.0) as sink:
        for s in VEHICLES:
            sink.on_plan(plan_report(s, 1.0))
        last_t = _feed(sink, 0.6)
        time.sleep(0.3)  # the fan-out thread catches up
        session = _client(ep)
        try:
            time.sleep(0.3)
            replies = {str(r.ok.key_expr): r.ok.payload.to_bytes() for r in session.get(keys.all, timeout=3.0) if r.ok}
            only_plans = [str(r.ok.key_expr) for r in session.get(f"{keys.root}/vehicle/*/plan", timeout=3.0) if r.ok]
        finally:
            session.close()
    expected = {keys.telemetry(s) for s in VEHICLES} | {keys.plan(s) for s in VEHICLES} | {keys.estimate, keys.status}
    assert set(replies) == expected
    docs = {k: parse_payload(k, v) for k, v in replies.items()}
    assert isinstance(docs[keys.estimate], EstimatePayload) and isinstance(docs[keys.status], Status)
    assert all(isinstance(docs[keys.plan(s)], Plan) for s in VEHICLES)
    for s in VEHICLES:
        tel = docs[keys.telemetry(s)]
        assert isinstance(tel, Telemetry) and tel.t == pytest.approx(last_t)  # the latest, not the first
    assert sorted(only_plans) == sorted(keys.plan(s) for s in VEHICLES)


def test_liveliness_shows_the_gcs_and_live_vehicles_only() -> None:
    ep = free_endpoint()
    keys = Keys()
    with ZenohSink(listen=ep) as sink:
        session = _client(ep)
        try:
            _feed(sink, 0.5)
            present = {str(r.ok.key_expr) for r in session.liveliness().get(keys.alive, timeout=2.0) if r.ok}
            assert present == {keys.alive_gcs} | {keys.alive_vehicle(s) for s in VEHICLES}
            _feed(sink, 0.5, lost={4})
            present = {str(r.ok.key_expr) for r in session.liveliness().get(keys.alive, timeout=2.0) if r.ok}
            assert keys.alive_vehicle(4) not in present and keys.alive_vehicle(3) in present
        finally:
            sink.close()
            time.sleep(0.3)
            gone = {str(r.ok.key_expr) for r in session.liveliness().get(keys.alive, timeout=2.0) if r.ok}
            session.close()
    assert gone == set()


def test_a_stalled_or_vanished_subscriber_does_not_slow_the_control_thread() -> None:
    ep = free_endpoint()
    sink = ZenohSink(listen=ep, telemetry_hz=1000.0)
    watch = WatchProcess(ep)
    try:
        assert watch.wait_for(lambda ls: len(ls) > 0, 30)
        os.kill(watch.proc.pid, signal.SIGSTOP)  # stalled: stops reading its socket
        # ~30,000 puts a second: the stalled reader's socket buffers fill well within the second
        calls_s = _timed_calls(sink, seconds=1.0, vehicles=60)
        published_while_stalled = sink.stats().published
        os.kill(watch.proc.pid, signal.SIGKILL)  # vanished
        calls_s += _timed_calls(sink, seconds=0.5, vehicles=60)
    finally:
        t0 = time.monotonic()
        sink.close()
        close_s = time.monotonic() - t0
        watch.stop()
    assert published_while_stalled > 1000  # the fan-out went on putting
    # a dict store under a lock: microseconds; the tail is the GIL handing over (5 ms switch interval)
    assert statistics.mean(calls_s) < 100e-6, statistics.mean(calls_s)
    assert sorted(calls_s)[int(0.99 * len(calls_s))] < 2e-3
    assert close_s < 6.0


def _timed_calls(sink: ZenohSink, seconds: float, vehicles: int) -> list[float]:
    out = []
    end = time.monotonic() + seconds
    k = 0
    while time.monotonic() < end:
        k += 1
        for s in range(1, vehicles + 1):
            r = vehicle_report(s, k * 0.01)
            t0 = time.perf_counter()
            sink.on_telemetry(r)
            out.append(time.perf_counter() - t0)
        time.sleep(0.001)
    return out


def test_a_zenoh_config_file_replaces_the_embedded_default(tmp_path: Path) -> None:
    ep = free_endpoint()
    conf = tmp_path / "zenoh.json5"
    conf.write_text(f'{{ mode: "peer", listen: {{ endpoints: ["{ep}"] }}, scouting: {{ multicast: {{ enabled: false }} }} }}')
    with ZenohSink(config_path=conf, listen=None) as sink:
        sink.on_telemetry(vehicle_report(1, 1.0))
        time.sleep(0.3)
        keys = _keys_held(ep)
    assert keys == [Keys().telemetry(1)]


def test_setup_problems_are_one_line(tmp_path: Path) -> None:
    bad = tmp_path / "bad.json5"
    bad.write_text("{ mode: ")
    with pytest.raises(FanoutError, match="bad.json5") as err:
        ZenohSink(config_path=bad)
    assert "\n" not in str(err.value)
    ep = free_endpoint()
    with ZenohSink(listen=ep):
        with pytest.raises(FanoutError, match="cannot open zenoh session"):
            ZenohSink(listen=ep)  # the endpoint is taken
    with pytest.raises(FanoutError, match="swarm"):
        ZenohSink(swarm="a/b", listen=None)
    with pytest.raises(FanoutError, match="telemetry_hz"):
        ZenohSink(listen=None, telemetry_hz=0)


def test_several_listen_endpoints_as_the_gcs_config_gives_them() -> None:
    ep1, ep2 = free_endpoint(), free_endpoint()
    with ZenohSink(listen=[ep1, ep2], mode="peer") as sink:
        sink.on_telemetry(vehicle_report(2, 3.0))
        time.sleep(0.2)
        got = {}
        for ep in (ep1, ep2):
            got[ep] = _keys_held(ep)
    assert got == {ep1: [Keys().telemetry(2)], ep2: [Keys().telemetry(2)]}


def test_a_value_that_cannot_be_encoded_is_counted_and_the_rest_goes_on(capfd) -> None:
    ep = free_endpoint()
    with ZenohSink(listen=ep, telemetry_hz=50.0) as sink:
        sink.on_telemetry(vehicle_report(1, 1.0, link="confused"))  # not a link state
        sink.on_telemetry(vehicle_report(2, 1.0))
        time.sleep(0.3)
        assert sink.errors == 1
        keys = _keys_held(ep)
    assert keys == [Keys().telemetry(2)]
    assert "vehicle/1/telemetry: cannot encode" in capfd.readouterr().err


def test_a_zenoh_error_in_the_fanout_thread_does_not_stop_publishing() -> None:
    """Issue 13, suspected: ``_run`` had no exception guard; one ``zenoh.ZError`` (here from
    declaring a publisher) ended the thread and nothing was published again, silently."""
    ep = free_endpoint()
    with ZenohSink(listen=ep, telemetry_hz=50.0) as sink:
        failed: list[int] = []

        class Flaky:  # the real session, but its first declare_publisher fails
            def __init__(self, session) -> None:
                self._s = session

            def __getattr__(self, name):
                return getattr(self._s, name)

            def declare_publisher(self, *a, **kw):
                if not failed:
                    failed.append(1)
                    raise zenoh.ZError("boom")
                return self._s.declare_publisher(*a, **kw)

        sink._session = Flaky(sink._session)
        _feed(sink, 0.5)
        before = sink._published
        _feed(sink, 0.5, t0=0.5)
        assert failed and sink._thread.is_alive() and sink._published > before
