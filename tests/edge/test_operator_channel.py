"""Operator commands over zenoh (gcs.edge.operator_channel, antijam command): authenticated or refused, all logged."""
from __future__ import annotations

import json
import os
import subprocess
import sys
import time
from collections.abc import Iterator
from pathlib import Path

import pytest
import zenoh

from gcs.edge.fanout import open_session, session_config
from gcs.edge.operator_channel import send_command
from gcs.edge.operator_request import Authenticator, OperatorCommand, mac_of, make_request, operator_key
from tests.edge.helpers import ROOT, PolledChannel, free_endpoint

KEY = bytes(range(32))
OTHER_KEY = bytes(range(1, 33))
NOW = 1_700_000_000.0


# --- the pure core --------------------------------------------------------------------

def _check(auth: Authenticator, doc: dict | bytes, now: float = NOW):
    payload = doc if isinstance(doc, bytes) else json.dumps(doc).encode()
    return auth.check(payload, now)


def test_signed_fresh_request_is_accepted_with_its_target() -> None:
    v = _check(Authenticator(KEY), make_request("set-target", {"x": 250.0, "y": -10.0}, KEY, "alice", NOW - 5))
    assert v.accepted and v.item is not None
    assert (v.item.command, v.item.operator, v.item.target) == ("set-target", "alice", (250.0, -10.0))


@pytest.mark.parametrize(
    "mutate, reason",
    [
        (lambda d: d.pop("mac"), "unsigned"),
        (lambda d: d.update(mac=mac_of(d, OTHER_KEY)), "bad mac"),
        (lambda d: d.update(mac="zz" * 32), "bad mac"),
        (lambda d: d.update(command="abort"), "bad mac"),  # changed after signing
        (lambda d: d.update(args={"x": 1.0, "y": 2.0}), "bad mac"),
    ],
    ids=["unsigned", "wrong-key", "garbage-mac", "tampered-command", "tampered-args"],
)
def test_unauthenticated_requests_are_refused(mutate, reason: str) -> None:
    doc = make_request("set-target", {"x": 250.0, "y": 0.0}, KEY, "mallory", NOW)
    mutate(doc)
    v = _check(Authenticator(KEY), doc)
    assert not v.accepted and v.item is None and v.reason.startswith(reason), v.reason


@pytest.mark.parametrize("age_s", [31.0, -31.0, 3600.0])
def test_stale_or_future_requests_are_refused(age_s: float) -> None:
    v = _check(Authenticator(KEY), make_request("hold", {}, KEY, "alice", NOW - age_s))
    assert not v.accepted and v.reason.startswith("stale"), v.reason


def test_replayed_nonce_is_refused_and_a_new_one_accepted() -> None:
    auth = Authenticator(KEY)
    doc = make_request("hold", {}, KEY, "alice", NOW)
    assert _check(auth, doc).accepted
    again = _check(auth, doc, NOW + 1)
    assert not again.accepted and again.reason.startswith("replayed")
    assert _check(auth, make_request("hold", {}, KEY, "alice", NOW + 1), NOW + 1).accepted


def test_replay_cache_is_bounded_and_forgotten_nonces_stay_refused() -> None:
    auth = Authenticator(KEY, cache_size=8)
    docs = [make_request("hold", {}, KEY, "alice", NOW + i * 0.01) for i in range(20)]
    assert all(_check(auth, d, NOW + 0.5).accepted for d in docs)
    assert len(auth._seen) == 8
    for d in docs:  # evicted ones are refused as stale, remembered ones as replayed
        v = _check(auth, d, NOW + 0.5)
        assert not v.accepted and v.reason.split(":")[0] in ("stale", "replayed")


@pytest.mark.parametrize(
    "payload, reason",
    [
        (b"\xff\xfe", "malformed: not UTF-8 JSON"),
        (b"{not json", "malformed: not UTF-8 JSON"),
        (b"[1, 2]", "malformed: not a JSON object"),
        ({"command": "hold"}, "unsigned"),
        ("bad-command", "malformed: command"),
        ("bad-args", "malformed: x"),
        ("nan-target", "malformed"),
        ("extra-field", "malformed: surprise"),
    ],
)
def test_malformed_requests_are_refused_with_the_field(payload, reason: str) -> None:
    if isinstance(payload, str):
        body = {"bad-command": ("launch", {}), "bad-args": ("set-target", {"y": 1.0}),
                "nan-target": ("set-target", {"x": float("nan"), "y": 1.0}), "extra-field": ("hold", {})}[payload]
        doc = {"schema": "antijam/command/2", "command": body[0], "args": body[1], "swarm": "default", "issued_at": NOW,
               "nonce": "n" * 16, "operator": "alice"}
        if payload == "extra-field":
            doc["surprise"] = 1
        doc["mac"] = mac_of(doc, operator_key(KEY)) if payload != "nan-target" else "00" * 32
        payload = json.dumps(doc).encode()
    v = _check(Authenticator(KEY), payload)
    assert not v.accepted and v.reason.startswith(reason), v.reason


def test_without_a_key_every_command_is_refused() -> None:
    v = _check(Authenticator(None), make_request("hold", {}, KEY, "alice", NOW))
    assert not v.accepted and "no swarm key" in v.reason


# --- over real zenoh sessions ----------------------------------------------------------

class Gcs(PolledChannel):
    """A channel on its own peer session, with a control thread that polls it."""

    def __init__(self, endpoint: str, log_path: Path, key: bytes | None = KEY, swarm: str = "t") -> None:
        self.session = open_session(session_config(listen=endpoint), "test gcs")
        super().__init__(self.session, swarm, key, log_path)

    def handle(self, cmd: OperatorCommand) -> tuple[bool, str]:
        if cmd.target == (666.0, 666.0):
            raise RuntimeError("boom")
        return super().handle(cmd)

    def close(self) -> None:
        super().close()
        self.session.close()


@pytest.fixture
def pair(tmp_path: Path) -> Iterator[tuple[Gcs, zenoh.Session, Path]]:
    endpoint, log = free_endpoint(), tmp_path / "commands.jsonl"
    gcs = Gcs(endpoint, log)
    client = open_session(session_config(connect=endpoint), "test operator")
    try:
        yield gcs, client, log
    finally:
        client.close()
        gcs.close()


def raw_get(session: zenoh.Session, payload: bytes | None, key: str = "antijam/t/command") -> list[dict]:
    """Send ``payload`` as it is; the reply documents. Retries while nothing is connected yet."""
    deadline = time.monotonic() + 5
    while True:
        replies = [json.loads(r.ok.payload.to_bytes()) for r in session.get(key, payload=payload, timeout=3) if r.ok]
        if replies or time.monotonic() > deadline or key != "antijam/t/command":
            return replies
        time.sleep(0.05)


def log_entries(log: Path) -> list[dict]:
    return [json.loads(line) for line in log.read_text().splitlines()]


def test_authenticated_set_target_reaches_the_handler(pair) -> None:
    gcs, client, log = pair
    reply = send_command(client, "t", "set-target", {"x": 250.0, "y": 10.0}, KEY, "alice", timeout_s=5)
    assert reply["schema"] == "antijam/command-reply/2"
    assert reply["accepted"] is True and reply["reason"] == "set-target applied"
    assert [(c.command, c.target, c.operator) for c in gcs.applied] == [("set-target", (250.0, 10.0), "alice")]
    [entry] = log_entries(log)
    assert entry["accepted"] and entry["operator"] == "alice" and entry["target"] == [250.0, 10.0]


def test_bad_requests_are_refused_never_applied_and_all_logged(pair) -> None:
    gcs, client, log = pair
    now = time.time()
    good = make_request("hold", {}, KEY, "alice", now, swarm="t")
    unsigned = {k: v for k, v in make_request("abort", {}, KEY, "eve", now, swarm="t").items() if k != "mac"}
    cases = {
        "unsigned": unsigned,
        "bad mac": make_request("abort", {}, OTHER_KEY, "mallory", now, swarm="t"),
        "stale": make_request("abort", {}, KEY, "oldtimer", now - 120, swarm="t"),
        "replayed": good,
    }
    assert raw_get(client, json.dumps(good).encode())[0]["accepted"] is True
    for reason, doc in cases.items():
        [reply] = raw_get(client, json.dumps(doc).encode())
        assert reply["accepted"] is False and reply["reason"].startswith(reason), (reason, reply)
    assert [c.command for c in gcs.applied] == ["hold"]
    entries = log_entries(log)
    assert [(e["operator"], e["accepted"]) for e in entries] == [
        ("alice", True), ("eve", False), ("mallory", False), ("oldtimer", False), ("alice", False)]
    assert all(e["reason"] for e in entries)
    text = log.read_text()
    assert KEY.hex() not in text and OTHER_KEY.hex() not in text
    assert all(d.get("mac", "-") not in text for d in cases.values())


def test_malformed_payloads_get_a_refusal_and_the_channel_keeps_serving(pair) -> None:
    gcs, client, log = pair
    for payload in (None, b"{not json", b"\x00" * 10_000, b'"a string"', json.dumps({"mac": 5}).encode()):
        [reply] = raw_get(client, payload)
        assert reply["accepted"] is False and reply["reason"].split(":")[0] in ("malformed", "unsigned"), reply
    [boom] = raw_get(client, json.dumps(make_request("set-target", {"x": 666.0, "y": 666.0}, KEY, "alice", time.time(), swarm="t")).encode())
    assert boom["accepted"] is False and "GCS error" in boom["reason"]
    assert send_command(client, "t", "resume", {}, KEY, "alice", timeout_s=5)["accepted"] is True
    assert [c.command for c in gcs.applied] == ["resume"]
    assert len(log_entries(log)) == 7


def test_wildcard_gets_are_not_commands(pair) -> None:
    gcs, client, log = pair
    send_command(client, "t", "hold", {}, KEY, "alice", timeout_s=5)  # the link is up
    assert raw_get(client, None, key="antijam/t/**") == []
    assert len(log_entries(log)) == 1 and len(gcs.applied) == 1


def _antijam_command(endpoint: str, *args: str, key_file: Path) -> subprocess.CompletedProcess:
    cmd = [sys.executable, "-m", "gcs.cli", "command", *args, "--swarm", "t", "--connect", endpoint,
           "--key-file", str(key_file), "--operator", "cli-op", "--timeout", "5"]
    env = {k: v for k, v in os.environ.items() if k != "ANTIJAM_SWARM_KEY"}
    return subprocess.run(cmd, cwd=ROOT, env=env, capture_output=True, text=True, timeout=30)


def test_antijam_command_end_to_end(tmp_path: Path) -> None:
    endpoint, log = free_endpoint(), tmp_path / "commands.jsonl"
    good, bad = tmp_path / "swarm.key", tmp_path / "other.key"
    good.write_text(KEY.hex())
    bad.write_text(OTHER_KEY.hex())
    gcs = Gcs(endpoint, log)
    try:
        ok = _antijam_command(endpoint, "set-target", "-40", "12.5", key_file=good)
        assert ok.returncode == 0, ok.stderr
        assert ok.stdout.strip() == "accepted: set-target applied"
        refused = _antijam_command(endpoint, "abort", key_file=bad)
        # issue 13: a reply the CLI cannot authenticate is no answer (anyone could have sent
        # it); what it said goes to stderr
        assert refused.returncode == 3, refused.stderr
        assert "not signed" in refused.stderr and "refused: bad mac" in refused.stderr
    finally:
        gcs.close()
    assert [(c.command, c.target) for c in gcs.applied] == [("set-target", (-40.0, 12.5))]
    assert [(e["operator"], e["command"], e["accepted"]) for e in log_entries(log)] == [
        ("cli-op", "set-target", True), ("cli-op", "abort", False)]


def test_antijam_command_bad_input_one_line_exit_2(tmp_path: Path) -> None:
    short = tmp_path / "short.key"
    short.write_text("ab" * 8)
    for args in (["set-target", "1"], ["hold", "3"], ["hold", "--swarm", "a/b"]):
        r = _antijam_command("tcp/127.0.0.1:9", *args, key_file=short)
        assert r.returncode == 2 and len(r.stderr.strip().splitlines()) == 1, r.stderr
    r = _antijam_command("tcp/127.0.0.1:9", "hold", key_file=short)
    assert r.returncode == 2 and "swarm key is 8 bytes" in r.stderr and "ab" * 8 not in r.stderr


# --- issue 13, item 4: what the mac covers, hostile JSON, the key, restarts --------------

def test_a_command_for_another_swarm_is_refused() -> None:
    v = _check(Authenticator(KEY, swarm="blue"), make_request("abort", {}, KEY, "alice", NOW, swarm="red"))
    assert not v.accepted and v.reason.startswith("wrong swarm"), v.reason
    doc = make_request("abort", {}, KEY, "alice", NOW, swarm="red")
    doc["swarm"] = "blue"  # re-addressed after signing: the mac covers the swarm
    v = _check(Authenticator(KEY, swarm="blue"), doc)
    assert not v.accepted and v.reason.startswith("bad mac"), v.reason


@pytest.mark.parametrize("depth", [2_000, 100_000])
def test_deeply_nested_json_is_refused_not_raised(depth: int) -> None:
    for payload in (b"[" * depth + b"]" * depth, b'{"mac": "x", "args": ' + b"[" * depth + b"]" * depth + b"}"):
        v = Authenticator(KEY).check(payload, NOW)
        assert not v.accepted and v.reason.startswith("malformed"), v.reason


def test_the_operator_key_is_not_the_signing_key() -> None:
    assert operator_key(KEY) != KEY and len(operator_key(KEY)) == 32
    doc = make_request("hold", {}, KEY, "alice", NOW)
    doc["mac"] = mac_of(doc, KEY)  # signed with the MAVLink signing key itself: what a vehicle holds
    v = _check(Authenticator(KEY), doc)
    assert not v.accepted and v.reason.startswith("bad mac"), v.reason


def test_an_operator_root_of_its_own_overrides_the_swarm_key(tmp_path: Path) -> None:
    from gcs.edge.keys import OPERATOR_KEY_ENV, load_operator_root
    f = tmp_path / "swarm.key"
    f.write_text(KEY.hex())
    f.chmod(0o600)
    assert load_operator_root(str(f), {}) == KEY
    assert load_operator_root(str(f), {OPERATOR_KEY_ENV: OTHER_KEY.hex()}) == OTHER_KEY


def test_a_request_issued_before_the_gcs_started_is_refused() -> None:
    """The nonce cache is not kept across a restart: what was issued before is refused
    instead, so a captured command cannot be replayed into a restarted GCS."""
    auth = Authenticator(KEY, started_at=NOW)
    v = _check(auth, make_request("hold", {}, KEY, "alice", NOW - 5), NOW + 1)
    assert not v.accepted and v.reason.startswith("stale: issued before this GCS started"), v.reason
    assert _check(auth, make_request("hold", {}, KEY, "alice", NOW + 0.5), NOW + 1).accepted


# --- issue 13, item 5: every part's reply, and only authenticated ones -------------------

class Refuser(Gcs):
    def handle(self, cmd: OperatorCommand) -> tuple[bool, str]:
        return False, "this part says no"


def test_every_parts_reply_is_collected_and_forged_replies_ignored(tmp_path: Path, capsys) -> None:
    from gcs.edge.operator_channel import send_to_parts
    ea, eb, ef = free_endpoint(), free_endpoint(), free_endpoint()
    a, b = Gcs(ea, tmp_path / "a.jsonl"), Refuser(eb, tmp_path / "b.jsonl")
    forger = open_session(session_config(listen=ef), "forger")
    fake = {"schema": "antijam/command-reply/2", "accepted": True, "reason": "trust me", "t": 0.0, "part": "zzz",
            "nonce": "", "mac": "00" * 32}
    q = forger.declare_queryable("antijam/t/command", lambda query: query.reply("antijam/t/command", json.dumps(fake)))
    client = open_session(session_config(connect=[ea, eb, ef]), "operator")
    try:
        deadline = time.monotonic() + 10
        while True:  # until every session is connected
            replies = send_to_parts(client, "t", "hold", {}, KEY, "alice", timeout_s=5)
            if len(replies) == 2 or time.monotonic() > deadline:
                break
            time.sleep(0.2)
    finally:
        client.close()
        q.undeclare()
        forger.close()
        a.close()
        b.close()
    assert sorted((r["accepted"], r["reason"]) for r in replies) == [(False, "this part says no"), (True, "hold applied")]
    assert {r["part"] for r in replies} == {str(a.session.zid()), str(b.session.zid())}
    assert "not signed" in capsys.readouterr().err


def test_antijam_command_prints_one_line_per_part(tmp_path: Path) -> None:
    ea, eb = free_endpoint(), free_endpoint()
    key = tmp_path / "swarm.key"
    key.write_text(KEY.hex())
    key.chmod(0o600)
    conf = tmp_path / "both.json5"  # the operator reaches both parts directly
    conf.write_text(json.dumps({"mode": "peer", "connect": {"endpoints": [ea, eb]},
                                "scouting": {"multicast": {"enabled": False}}}))
    a = Gcs(ea, tmp_path / "a.jsonl")
    b_session = open_session(session_config(listen=eb), "part b")
    b = PolledChannel(b_session, "t", KEY, tmp_path / "b.jsonl")
    b.handle = lambda cmd: (False, "part b refuses")  # type: ignore[method-assign]
    b.channel._handler = b.handle
    try:
        for _ in range(3):  # until the operator's session is up to both
            r = _antijam_command(ea, "hold", "--config", str(conf), key_file=key)
            if len(r.stdout.strip().splitlines()) == 2:
                break
    finally:
        b.close()
        b_session.close()
        a.close()
    lines = r.stdout.strip().splitlines()
    assert r.returncode == 1, (r.stdout, r.stderr)
    assert sorted(line.split(": ", 1)[1] for line in lines) == ["accepted: hold applied", "refused: part b refuses"], lines
    assert all(line.startswith("part ") for line in lines)
