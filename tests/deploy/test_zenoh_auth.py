"""zenoh's own access control from deploy/zenoh/: user/password, the ACL, TLS with client certificates.

Each test starts ``antijam router`` from a committed config on a free port (killed by pid)
and real client sessions through it.
"""
from __future__ import annotations

import json
import os
import shutil
import signal
import socket
import subprocess
import sys
import time
from collections.abc import Callable, Iterator
from contextlib import contextmanager
from pathlib import Path

import pytest
import zenoh

from gcs.edge.fanout import ZenohSink
from gcs.edge.operator_channel import send_command
from gcs.edge.operator_request import OperatorError
from tests.edge.helpers import PolledChannel, status_report

ROOT = Path(__file__).resolve().parents[2]
ZDIR = ROOT / "deploy" / "zenoh"
KEY = bytes(range(32))


def free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


@contextmanager
def router(config: Path, endpoint: str) -> Iterator[None]:
    """``antijam router --config config --listen endpoint``, run from the repo root."""
    proc = subprocess.Popen([sys.executable, "-m", "gcs.cli", "router", "--config", str(config), "--listen", endpoint],
                            cwd=ROOT, stderr=subprocess.PIPE, text=True)
    try:
        line = proc.stderr.readline() if proc.stderr else ""
        assert "listening on" in line, line + (proc.stderr.read() if proc.stderr and proc.poll() is not None else "")
        yield
    finally:
        os.kill(proc.pid, signal.SIGKILL)
        proc.wait(timeout=10)


def client_config(name: str, endpoint: str, **overrides: str) -> zenoh.Config:
    """A committed client config with its endpoint (and any other key) replaced."""
    conf = zenoh.Config.from_file(str(ZDIR / name))
    conf.insert_json5("connect/endpoints", json.dumps([endpoint]))
    for key, value in overrides.items():
        conf.insert_json5(key.replace("__", "/"), json.dumps(value))
    return conf


def collect(session: zenoh.Session, key: str) -> list[tuple[str, str]]:
    got: list[tuple[str, str]] = []
    session.declare_subscriber(key, lambda s: got.append((str(s.key_expr), s.payload.to_string())))
    return got


def wait_for(pred: Callable[[], bool], timeout_s: float = 10.0) -> bool:
    deadline = time.monotonic() + timeout_s
    while not pred() and time.monotonic() < deadline:
        time.sleep(0.05)
    return pred()


def test_usrpwd_right_password_exchanges_data_wrong_one_gets_nothing_through() -> None:
    endpoint = f"tcp/127.0.0.1:{free_port()}"
    with router(ZDIR / "router-usrpwd.json5", endpoint):
        with zenoh.open(client_config("watch-client-usrpwd.json5", endpoint)) as watch:
            got = collect(watch, "antijam/**")
            refusals = []
            for password in ("wrong-password", None):
                overrides = {"transport__auth__usrpwd__password": password} if password else {
                    "transport__auth__usrpwd__user": "", "transport__auth__usrpwd__password": ""}
                with pytest.raises(zenoh.ZError) as e:
                    zenoh.open(client_config("gcs-client-usrpwd.json5", endpoint, **overrides))
                refusals.append(str(e.value).split(" at ")[0])
            with zenoh.open(client_config("gcs-client-usrpwd.json5", endpoint)) as gcs:
                for i in range(5):
                    gcs.put("antijam/t/status", f"m{i}")
                assert wait_for(lambda: len(got) >= 5), got
    print(f"\nusrpwd: right password -> {len(got)} samples through; wrong/none -> {refusals}")
    assert [p for _, p in got] == [f"m{i}" for i in range(5)]


class _Gcs(PolledChannel):
    """The GCS's zenoh side as a user of the router: its fan-out and its command channel."""

    def __init__(self, config: Path, log: Path) -> None:
        self.sink = ZenohSink(swarm="t", config_path=config)
        super().__init__(self.sink.session, "t", KEY, log)

    def close(self) -> None:
        super().close()
        self.sink.close()


def test_acl_only_the_gcs_publishes_telemetry_and_only_the_operator_commands(tmp_path: Path) -> None:
    endpoint = f"tcp/127.0.0.1:{free_port()}"
    gcs_conf = tmp_path / "gcs.json"
    gcs_conf.write_text(str(client_config("gcs-client-usrpwd.json5", endpoint)))
    forged = {"antijam/t/vehicle/1/telemetry", "antijam/t/status", "antijam/t/jammer/estimate"}
    with router(ZDIR / "router-usrpwd.json5", endpoint):
        gcs = _Gcs(gcs_conf, tmp_path / "commands.jsonl")
        try:
            with zenoh.open(client_config("gcs-client-usrpwd.json5", endpoint)) as gcs_sub, \
                    zenoh.open(client_config("operator-client-usrpwd.json5", endpoint)) as operator, \
                    zenoh.open(client_config("watch-client-usrpwd.json5", endpoint)) as watch:
                seen_by_gcs = collect(gcs_sub, "antijam/t/**")
                seen_by_watch = collect(watch, "antijam/t/**")
                reply = send_command(operator, "t", "set-target", {"x": 200.0, "y": 5.0}, KEY, "alice", timeout_s=5)
                assert reply["accepted"], reply
                with pytest.raises(OperatorError, match="no GCS serves it|did not answer"):  # the router drops it
                    send_command(watch, "t", "abort", {}, KEY, "eve", timeout_s=1.5)
                for key in forged:
                    operator.put(key, "forged by operator")
                    watch.put(key, "forged by watch")
                procs = {user: _antijam_command(tmp_path, endpoint, user) for user in ("operator", "watch")}
                cli = {user: _finish(p) for user, p in procs.items()}
                gcs.sink.on_status(status_report(1.0, 1))
                assert wait_for(lambda: any(k == "antijam/t/status" for k, _ in seen_by_watch)), seen_by_watch
                time.sleep(0.5)  # the forged puts were sent first: give them as long again
        finally:
            gcs.close()
    print(f"\nACL: GCS subscriber saw {len(seen_by_gcs)} samples, forged ones: "
          f"{sum('forged' in p for _, p in seen_by_gcs)}; commands applied: {[c.command for c in gcs.applied]}")
    assert not [p for _, p in seen_by_gcs if "forged" in p]
    assert any(k == "antijam/t/status" and "forged" not in p for k, p in seen_by_gcs)
    assert (cli["operator"].returncode, cli["operator"].stdout.strip()) == (0, "accepted: hold applied"), cli["operator"].stderr
    assert cli["watch"].returncode == 3 and "antijam/t/command" in cli["watch"].stderr, cli["watch"].stderr
    assert [(c.command, c.operator) for c in gcs.applied] == [("set-target", "alice"), ("hold", "cli-operator")]


def _antijam_command(tmp_path: Path, endpoint: str, user: str) -> subprocess.Popen:
    """``antijam command hold`` as ``user`` of the router (its committed client config), started."""
    conf, key = tmp_path / f"{user}.json", tmp_path / "swarm.key"
    conf.write_text(str(client_config(f"{user}-client-usrpwd.json5", endpoint)))
    key.write_text(KEY.hex())
    cmd = [sys.executable, "-m", "gcs.cli", "command", "hold", "--swarm", "t", "--config", str(conf),
           "--key-file", str(key), "--operator", f"cli-{user}", "--timeout", "2"]
    return subprocess.Popen(cmd, cwd=ROOT, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)


def _finish(proc: subprocess.Popen, timeout_s: float = 30.0) -> subprocess.CompletedProcess:
    try:
        out, err = proc.communicate(timeout=timeout_s)
    except subprocess.TimeoutExpired:
        os.kill(proc.pid, signal.SIGKILL)
        out, err = proc.communicate(timeout=10)
    return subprocess.CompletedProcess(proc.args, proc.returncode, out, err)


def _openssl(*args: str, cwd: Path) -> None:
    subprocess.run(["openssl", *args], cwd=cwd, check=True, capture_output=True, timeout=30)


def make_test_pki(d: Path) -> None:
    """A throwaway CA, a router certificate for 127.0.0.1 and a client certificate (openssl CLI)."""
    _openssl("req", "-x509", "-newkey", "rsa:2048", "-nodes", "-keyout", "ca.key", "-out", "ca.pem", "-days", "1",
             "-subj", "/CN=antijam-test-ca", cwd=d)
    for name, san in (("router", "subjectAltName=IP:127.0.0.1,DNS:localhost\n"), ("client", "")):
        (d / f"{name}.ext").write_text(san + "basicConstraints=CA:FALSE\nextendedKeyUsage=serverAuth,clientAuth\n")
        _openssl("req", "-newkey", "rsa:2048", "-nodes", "-keyout", f"{name}.key", "-out", f"{name}.csr",
                 "-subj", f"/CN=antijam-{name}", cwd=d)
        _openssl("x509", "-req", "-in", f"{name}.csr", "-CA", "ca.pem", "-CAkey", "ca.key", "-CAcreateserial",
                 "-out", f"{name}.pem", "-days", "1", "-extfile", f"{name}.ext", cwd=d)


@pytest.mark.skipif(shutil.which("openssl") is None, reason="no openssl CLI to make a test CA")
def test_tls_router_admits_only_clients_with_a_certificate_from_the_ca(tmp_path: Path) -> None:
    make_test_pki(tmp_path)
    port = free_port()
    conf = zenoh.Config.from_file(str(ZDIR / "router-tls.json5"))
    for key, file in (("listen_certificate", "router.pem"), ("listen_private_key", "router.key"), ("root_ca_certificate", "ca.pem")):
        conf.insert_json5(f"transport/link/tls/{key}", json.dumps(str(tmp_path / file)))
    (tmp_path / "router.json").write_text(str(conf))
    endpoint = f"tls/127.0.0.1:{port}"
    tls = {f"transport__link__tls__{k}": str(tmp_path / f) for k, f in (
        ("root_ca_certificate", "ca.pem"), ("connect_certificate", "client.pem"), ("connect_private_key", "client.key"))}
    with router(tmp_path / "router.json", endpoint):
        with zenoh.open(client_config("client-tls.json5", endpoint, **tls)) as sub, \
                zenoh.open(client_config("client-tls.json5", endpoint, **tls)) as pub:
            got = collect(sub, "antijam/**")
            # keep publishing until the subscription has reached the router: puts made before
            # it propagates are (rightly) dropped, and an idle machine gets there first
            deadline = time.monotonic() + 15.0
            i = 0
            while len(got) < 3 and time.monotonic() < deadline:
                pub.put("antijam/t/status", f"m{i}")
                i += 1
                time.sleep(0.1)
            assert len(got) >= 3, got
        no_cert = zenoh.Config.from_file(str(ZDIR / "client-tls.json5"))
        no_cert.insert_json5("connect/endpoints", json.dumps([endpoint]))
        no_cert.insert_json5("transport/link/tls/root_ca_certificate", json.dumps(str(tmp_path / "ca.pem")))
        no_cert.insert_json5("transport/link/tls/connect_certificate", "null")
        no_cert.insert_json5("transport/link/tls/connect_private_key", "null")
        no_cert.insert_json5("transport/link/tls/enable_mtls", "false")
        plain = client_config("watch-client.json5", f"tcp/127.0.0.1:{port}")
        for conf in (no_cert, plain):
            with pytest.raises(zenoh.ZError):
                zenoh.open(conf)
    print(f"\nTLS: {len(got)} samples between certified clients; no client certificate and plain tcp refused")
