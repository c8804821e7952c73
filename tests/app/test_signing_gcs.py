"""MAVLink 2 signing on the GCS side, over real UDP against the stub process.

A stub started with ``--require-signing`` and a key file serves only signed frames: the
GCS with the key finds the vehicles and uploads their missions; without the key (or with
another key) the stub ignores it. A GCS that requires signing ignores an unsigned
vehicle's telemetry, and counts what it refused. The key never shows up in what the GCS
daemon prints, in its .tlog or in what it publishes over zenoh.
"""
from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

from tests.edge.helpers import ROOT, WatchProcess, free_endpoint
from tests.reliability.helpers import (
    KEY_HEX, OTHER_KEY_HEX, key_file, record, service, small_scenario, step_until, stub_process, uploaded,
)

SC = small_scenario(n=2)


def _stub_counters(truth: Path) -> dict[str, int]:
    try:
        return json.loads(truth.read_text(encoding="utf-8"))["counters"]["total"]
    except (OSError, ValueError, KeyError):
        return {}


def test_gcs_with_the_key_flies_a_signed_swarm(tmp_path: Path) -> None:
    key = key_file(tmp_path)
    with stub_process(SC, tmp_path, 10.0, ("--signing-key-file", str(key), "--require-signing")) as stub:
        with service(SC, stub.base, signing_key_file=str(key), require_signing=True) as svc:
            ok = step_until(svc, lambda: uploaded(svc, 2), 30.0)
            c = svc.links.counters()
        err = stub.stop()
    record("signing", case="GCS with the key -> stub requiring signing", accepted=ok,
           detail=f"{c.get('good_signature', 0)} signed frames in")
    assert ok, (svc.uploader.counters, c, err[-500:])
    assert c["good_signature"] > 100 and c["unsigned"] == 0 and c["bad_signature"] == 0, c


@pytest.mark.parametrize("gcs_key", [None, OTHER_KEY_HEX], ids=["no-key", "wrong-key"])
def test_stub_requiring_signing_ignores_a_gcs_without_the_key(tmp_path: Path, gcs_key: str | None) -> None:
    key = key_file(tmp_path)
    over = {} if gcs_key is None else {"signing_key_file": str(key_file(tmp_path, gcs_key, "other.key"))}
    kind = "unsigned" if gcs_key is None else "bad_signature"
    with stub_process(SC, tmp_path, 10.0, ("--signing-key-file", str(key), "--require-signing")) as stub:
        with service(SC, stub.base, **over) as svc:
            # until the stub has refused what the GCS sent (its counters: once a simulated
            # second) and the GCS has had a wall second of heartbeats to be answered
            t0 = time.monotonic()
            step_until(svc, lambda: time.monotonic() - t0 > 1.0 and _stub_counters(stub.truth).get(kind, 0) > 0, 6.0)
            step_until(svc, lambda: False, 0.3)  # an answer to the last refused frame would be here by now
            found = len(svc.swarm.vehicles)
        err = stub.stop()
    n = _stub_counters(stub.truth)
    refused = n.get(kind, 0)
    record("signing", case=f"GCS {'without a key' if gcs_key is None else 'with another key'} -> stub requiring signing",
           accepted=found > 0, detail=f"stub refused {refused} frames")
    assert found == 0, "the stub answered a GCS that cannot sign"
    assert refused > 0, (n, err[-500:])


def test_gcs_requiring_signing_ignores_unsigned_telemetry(tmp_path: Path) -> None:
    key = key_file(tmp_path)
    with stub_process(SC, tmp_path, 10.0) as stub:  # the stub signs nothing
        with service(SC, stub.base, signing_key_file=str(key), require_signing=True) as svc:
            t0 = time.monotonic()  # a wall second, and the vehicles' streams heard and refused
            step_until(svc, lambda: time.monotonic() - t0 > 1.0 and svc.links.counters()["unsigned"] > 20, 6.0)
            c = svc.links.counters()
            found = len(svc.swarm.vehicles)
    record("signing", case="unsigned vehicle -> GCS requiring signing", accepted=found > 0,
           detail=f"GCS refused {c['unsigned']} unsigned frames")
    assert found == 0, c
    assert c["frames_in"] == c["unsigned_allowed"], c  # only what a radio sends unsigned (RADIO_STATUS) passed
    assert c["unsigned"] > 20, c  # the vehicles stream at 1+ Hz each: they were heard and refused


def test_gcs_not_requiring_signing_accepts_unsigned_telemetry_and_signs(tmp_path: Path) -> None:
    key = key_file(tmp_path)
    with stub_process(SC, tmp_path, 10.0, ("--signing-key-file", str(key))) as stub:  # stub signs, accepts either
        with service(SC, stub.base, signing_key_file=str(key)) as svc:
            ok = step_until(svc, lambda: len(svc.swarm.vehicles) == 2, 15.0)
            step_until(svc, lambda: False, 1.0)  # the requests and commands that follow discovery
        deadline = time.monotonic() + 5.0  # the stub writes its counters once a simulated second
        while _stub_counters(stub.truth).get("good_signature", 0) == 0 and time.monotonic() < deadline:
            time.sleep(0.05)
        time.sleep(0.2)  # one more write, after the last frame the GCS sent
    n = _stub_counters(stub.truth)
    assert ok
    assert n.get("good_signature", 0) > 0 and n.get("unsigned", 0) == 0, n  # what the GCS sent was signed


def test_the_key_is_never_printed_logged_or_published(tmp_path: Path) -> None:
    key = key_file(tmp_path)
    raw = bytes.fromhex(KEY_HEX)
    endpoint = free_endpoint()
    with stub_process(SC, tmp_path, 10.0, ("--signing-key-file", str(key), "--require-signing")) as stub:
        cfg = tmp_path / "gcs.toml"
        tlog = tmp_path / "run.tlog"
        urls = ", ".join(f'{{ url = "udpout:127.0.0.1:{stub.base + i}" }}' for i in range(2))
        cfg.write_text(f'endpoints = [{urls}]\nvehicles = 2\ntarget = {{ x = 80.0, y = 0.0 }}\n'
                       f'signing_key_file = "{key}"\nrequire_signing = true\ntlog = "{tlog}"\n'
                       f'[zenoh]\nlisten = ["{endpoint}"]\n', encoding="utf-8")
        env = dict(os.environ, PYTHONUNBUFFERED="1")
        gcs = subprocess.Popen([sys.executable, "-m", "gcs.cli", "gcs", "--config", str(cfg)], cwd=ROOT, env=env,
                               stdout=subprocess.PIPE, stderr=subprocess.STDOUT, start_new_session=True)
        watch = None
        try:
            watch = WatchProcess(endpoint)  # it connects once the daemon listens
            watch.wait_for(lambda lines: sum("telemetry" in json.dumps(x) for x in lines) >= 10, 40.0)
        finally:
            if watch is not None:
                watch.stop()
            if gcs.poll() is None:
                os.killpg(gcs.pid, signal.SIGINT)
            try:
                out, _ = gcs.communicate(timeout=20)
            except subprocess.TimeoutExpired:
                os.killpg(gcs.pid, signal.SIGKILL)
                out, _ = gcs.communicate(timeout=5)
    published = "\n".join(json.dumps(x) for x in watch.lines).encode()
    assert sum(b"telemetry" in json.dumps(x).encode() for x in watch.lines) >= 10, out[-1500:]
    blob = out + tlog.read_bytes() + published
    for needle in (KEY_HEX.encode(), KEY_HEX.upper().encode(), raw, raw.hex().encode()):
        assert needle not in blob
    assert tlog.stat().st_size > 1000
