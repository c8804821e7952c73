"""The swarm key (``gcs.protocol.signing.load_swarm_key``) and ``antijam sitl``'s signing options.

Key material comes from a file (64 hex digits or 32 raw bytes), a passphrase hashed as
MAVProxy's ``signing setup`` does, or the environment; every error is one line naming
the file or the variable, and never the key.
"""
from __future__ import annotations

import hashlib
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
    load_swarm_key,
    timestamp_ticks,
)

ROOT = Path(__file__).resolve().parents[2]
KEY = bytes(range(100, 132))


def test_key_from_a_hex_file_a_raw_file_the_environment_or_a_passphrase(tmp_path: Path) -> None:
    hex_file, raw_file = tmp_path / "swarm.key", tmp_path / "swarm.bin"
    hex_file.write_text(KEY.hex().upper() + "\n")
    raw_file.write_bytes(KEY)
    assert load_swarm_key(str(hex_file), {}) == KEY
    assert load_swarm_key(str(raw_file), {}) == KEY
    assert load_swarm_key(None, {KEY_ENV: KEY.hex()}) == KEY
    assert load_swarm_key(str(hex_file), {KEY_ENV: "00" * 32}) == KEY  # the file wins
    assert load_swarm_key(None, {}) is None
    assert load_swarm_key(None, {KEY_ENV: ""}) is None
    # MAVProxy: signing setup PASSPHRASE -> key = sha256(passphrase)
    assert key_from_passphrase("correct horse") == hashlib.sha256(b"correct horse").digest()
    assert load_swarm_key(None, {}, passphrase="correct horse") == hashlib.sha256(b"correct horse").digest()
    assert load_swarm_key(None, {PASSPHRASE_ENV: "correct horse"}) == hashlib.sha256(b"correct horse").digest()


@pytest.mark.parametrize("content, expect", [
    (b"abc", "not a swarm key"),
    (b"00" * 16, "swarm key is 16 bytes, expected 32"),
    (bytes(31), "not a swarm key"),
    (b"zz" * 32, "not a swarm key"),
])
def test_bad_key_files_get_one_line_naming_the_file_and_not_the_key(tmp_path: Path, content: bytes, expect: str) -> None:
    f = tmp_path / "k"
    f.write_bytes(content)
    with pytest.raises(SigningKeyError) as e:
        load_swarm_key(str(f), {})
    msg = str(e.value)
    assert str(f) in msg and expect in msg and "\n" not in msg
    if len(content) >= 8:
        assert content.decode("latin-1") not in msg


def test_missing_file_and_bad_variable_are_named_but_the_value_is_not(tmp_path: Path) -> None:
    with pytest.raises(SigningKeyError, match=r"key file .*nope: No such file"):
        load_swarm_key(str(tmp_path / "nope"), {})
    secret_ish = "ab" * 31 + "x!"
    with pytest.raises(SigningKeyError) as e:
        load_swarm_key(None, {KEY_ENV: secret_ish})
    assert f"${KEY_ENV}" in str(e.value) and secret_ish not in str(e.value)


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
