"""The swarm key as the stub takes it (its own file read, ``gcs.protocol.signing.swarm_key``'s
rule) and ``antijam sitl``'s signing options. The GCS's loader is tested in
tests/edge/test_keys.py.

Every error is one line naming the file or the variable, and never the key.
"""
from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path

import pytest

from gcs.protocol.signing import (
    KEY_ENV,
    PASSPHRASE_ENV,
    SigningConfig,
    SigningKeyError,
    key_from_passphrase,
    swarm_key,
    timestamp_ticks,
)
from sitl_stub.__main__ import _signing, build_parser

ROOT = Path(__file__).resolve().parents[2]
KEY = bytes(range(100, 132))


def test_the_stub_reads_its_key_file_itself_and_the_protocol_parses_it(tmp_path: Path,
                                                                       monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.delenv(KEY_ENV, raising=False)
    monkeypatch.delenv(PASSPHRASE_ENV, raising=False)
    hex_file = tmp_path / "swarm.key"
    hex_file.write_text(KEY.hex() + "\n")
    args = build_parser().parse_args(["--signing-key-file", str(hex_file), "--signing-link-id", "7"])
    cfg = _signing(args)
    assert cfg is not None and (cfg.key, cfg.require, cfg.link_id) == (KEY, False, 7)
    assert _signing(build_parser().parse_args([])) is None
    with pytest.raises(SigningKeyError, match=r"key file .*nope: No such file"):
        _signing(build_parser().parse_args(["--signing-key-file", str(tmp_path / "nope")]))


def test_swarm_key_is_chosen_from_bytes_with_no_file_read() -> None:
    assert swarm_key(("swarm.key", KEY.hex().encode() + b"\n"), {KEY_ENV: "00" * 32}) == KEY  # the file wins
    assert swarm_key(("swarm.bin", KEY), {}) == KEY
    assert swarm_key(None, {KEY_ENV: KEY.hex()}) == KEY
    assert swarm_key(None, {}, passphrase="correct horse") == key_from_passphrase("correct horse")
    assert swarm_key(None, {}) is None
    with pytest.raises(SigningKeyError, match=r"^key file swarm\.key: swarm key is 16 bytes, expected 32$"):
        swarm_key(("swarm.key", b"00" * 16), {})
    with pytest.raises(SigningKeyError, match="passphrase is empty"):
        swarm_key(None, {}, passphrase="")


def test_config_checks_its_key_and_never_shows_it() -> None:
    cfg = SigningConfig(KEY, require=True, link_id=3)
    text = repr(cfg) + str(cfg)
    assert KEY.hex() not in text and repr(KEY) not in text and cfg.key_id in text
    with pytest.raises(SigningKeyError):
        SigningConfig(KEY[:31])
    with pytest.raises(SigningKeyError):
        SigningConfig(KEY, link_id=256)


def test_timestamps_count_10_us_since_2015() -> None:
    assert timestamp_ticks(1420070400.0) == 0
    assert timestamp_ticks(1420070401.5) == 150_000
    assert timestamp_ticks(0.0) == 0  # a clock before 2015 does not go negative


def _sitl(args: list[str], env: dict[str, str]) -> subprocess.CompletedProcess[str]:
    full = {k: v for k, v in os.environ.items() if k not in (KEY_ENV, PASSPHRASE_ENV)}
    full.update(env)
    return subprocess.run([sys.executable, "-m", "sitl_stub", *args], cwd=ROOT, env=full, capture_output=True,
                          text=True, timeout=60)


def test_sitl_cli_refuses_require_without_a_key_and_a_bad_key_file(tmp_path: Path) -> None:
    r = _sitl(["--require-signing", "--base-port", "0", "--duration", "1"], {})
    assert r.returncode == 2 and r.stderr.count("\n") == 1
    assert r.stderr.startswith("antijam sitl: error: --require-signing: no key")
    bad = tmp_path / "bad.key"
    bad.write_text("cafe" * 15 + "\n")
    r = _sitl(["--signing-key-file", str(bad), "--base-port", "0", "--duration", "1"], {})
    assert r.returncode == 2 and r.stderr.strip() == f"antijam sitl: error: key file {bad}: swarm key is 30 bytes, expected 32"


def test_sitl_cli_with_a_key_from_the_environment_runs_and_prints_counters_never_the_key() -> None:
    r = _sitl(["--require-signing", "--base-port", "0", "--duration", "2", "--speed", "20"], {KEY_ENV: KEY.hex()})
    assert r.returncode == 0, r.stderr
    assert KEY.hex() not in r.stderr + r.stdout
    assert "sitl counters: " in r.stderr
