"""The swarm key as the GCS loads it (``gcs.edge.keys.load_swarm_key``: config, operator channel, CLI).

Key material comes from a file (64 hex digits or 32 raw bytes), a passphrase hashed as
MAVProxy's ``signing setup`` does, or the environment; every error is one line naming
the file or the variable, and never the key.
"""
from __future__ import annotations

import hashlib
from pathlib import Path

import pytest

from gcs.edge.keys import SigningKeyError, load_swarm_key
from gcs.protocol.signing import KEY_ENV, PASSPHRASE_ENV, key_from_passphrase

KEY = bytes(range(100, 132))
OTHER_KEY = bytes(range(1, 33))


def test_key_from_a_hex_file_a_raw_file_the_environment_or_a_passphrase(tmp_path: Path) -> None:
    hex_file, raw_file, lower_file = tmp_path / "swarm.key", tmp_path / "swarm.bin", tmp_path / "k.hex"
    hex_file.write_text(KEY.hex().upper() + "\n")
    raw_file.write_bytes(KEY)
    lower_file.write_text(KEY.hex() + "\n")
    assert load_swarm_key(str(hex_file), {}) == KEY
    assert load_swarm_key(str(lower_file), {}) == KEY
    assert load_swarm_key(str(raw_file), {}) == KEY
    assert load_swarm_key(None, {KEY_ENV: KEY.hex()}) == KEY
    assert load_swarm_key(str(hex_file), {KEY_ENV: "00" * 32}) == KEY  # the file wins
    assert load_swarm_key(str(hex_file), {KEY_ENV: OTHER_KEY.hex()}) == KEY  # the file wins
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


def test_errors_never_show_the_key(tmp_path: Path) -> None:
    short = tmp_path / "short.hex"
    short.write_text("ab" * 16)
    for path, env in ((str(short), {}), (None, {KEY_ENV: "ab" * 16}), (None, {KEY_ENV: "secret!"}),
                      (str(tmp_path / "missing"), {})):
        with pytest.raises(SigningKeyError) as e:
            load_swarm_key(path, env)
        assert "ab" * 16 not in str(e.value) and "secret" not in str(e.value) and "\n" not in str(e.value)


def test_a_key_file_open_to_others_is_used_with_a_one_line_warning(tmp_path: Path) -> None:
    """Issue 13: a group/world-readable key file was accepted silently."""
    f = tmp_path / "swarm.key"
    f.write_text(KEY.hex())
    said: list[str] = []
    f.chmod(0o644)
    assert load_swarm_key(str(f), {}, warn=said.append) == KEY
    assert len(said) == 1 and "0644" in said[0] and "chmod 600" in said[0] and KEY.hex() not in said[0]
    f.chmod(0o600)
    said.clear()
    assert load_swarm_key(str(f), {}, warn=said.append) == KEY and said == []
