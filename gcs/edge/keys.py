"""The swarm key read where the GCS starts: one loader for the config, the operator channel and the CLI.

The key is the MAVLink 2 signing key and the operator commands' HMAC key at once. Which
source wins, and how its text becomes 32 bytes, is the protocol's pure rule
(``gcs.protocol.signing.swarm_key``); this module only reads the file, since the sans-IO
protocol layer may not.
"""
from __future__ import annotations

from collections.abc import Mapping
from pathlib import Path

from gcs.protocol.signing import SigningKeyError, swarm_key, unreadable_key_file

__all__ = ["SigningKeyError", "load_swarm_key", "read_key_file"]


def read_key_file(path: str) -> tuple[str, bytes]:
    """The key file's name and bytes, for ``swarm_key``; ``SigningKeyError`` (never its content) if unreadable."""
    try:
        return path, Path(path).read_bytes()
    except OSError as e:
        raise unreadable_key_file(path, e) from None


def load_swarm_key(path: str | None, env: Mapping[str, str], passphrase: str | None = None) -> bytes | None:
    """The swarm's 32-byte key, or None when none is configured.

    In order: the file at ``path`` (64 hex digits, or 32 raw bytes); ``passphrase``
    (hashed as MAVProxy does); ``$ANTIJAM_SWARM_KEY`` (64 hex digits);
    ``$ANTIJAM_SWARM_PASSPHRASE``. Raises ``SigningKeyError`` naming the file or the
    variable, never the key.
    """
    return swarm_key(read_key_file(path) if path else None, env, passphrase)
