"""The swarm key read where the GCS starts: one loader for the config, the operator channel and the CLI.

The swarm key is the MAVLink 2 signing key, and the root the operator commands' key is
derived from (``gcs.edge.operator_request.operator_key``: never the same bytes). Which
source wins, and how its text becomes 32 bytes, is the protocol's pure rule
(``gcs.protocol.signing.swarm_key``); this module only reads the file, since the sans-IO
protocol layer may not. ``$ANTIJAM_OPERATOR_KEY`` (64 hex digits), where set on the GCS
and the operator's machine alike, is the operators' own root: vehicles, which hold the
signing key, then cannot command the swarm.

A key file that its group or others may read is used, with a one-line warning on
stderr naming the file and its mode (``chmod 600`` it); nothing of the key is printed.
"""
from __future__ import annotations

import stat
import sys
from collections.abc import Callable, Mapping
from pathlib import Path

from gcs.protocol.signing import SigningKeyError, parse_key, swarm_key, unreadable_key_file

__all__ = ["SigningKeyError", "load_operator_root", "load_swarm_key", "read_key_file"]

OPERATOR_KEY_ENV = "ANTIJAM_OPERATOR_KEY"  # 64 hex digits: the operators' own root key


def _stderr(line: str) -> None:
    print(line, file=sys.stderr)


def loose_permissions(path: str) -> str | None:
    """A warning when the file at ``path`` is readable or writable by its group or others, else None."""
    try:
        mode = Path(path).stat().st_mode
    except OSError:
        return None
    if not mode & (stat.S_IRWXG | stat.S_IRWXO):
        return None
    return f"warning: key file {path} is open to its group or others (mode {stat.S_IMODE(mode):04o}): chmod 600 it"


def read_key_file(path: str) -> tuple[str, bytes]:
    """The key file's name and bytes, for ``swarm_key``; ``SigningKeyError`` (never its content) if unreadable."""
    try:
        data = Path(path).read_bytes()
    except OSError as e:
        raise unreadable_key_file(path, e) from None
    return path, data


def load_swarm_key(path: str | None, env: Mapping[str, str], passphrase: str | None = None,
                   warn: Callable[[str], None] = _stderr) -> bytes | None:
    """The swarm's 32-byte key, or None when none is configured.

    In order: the file at ``path`` (64 hex digits, or 32 raw bytes); ``passphrase``
    (hashed as MAVProxy does); ``$ANTIJAM_SWARM_KEY`` (64 hex digits);
    ``$ANTIJAM_SWARM_PASSPHRASE``. Raises ``SigningKeyError`` naming the file or the
    variable, never the key. A file open to its group or others is used, and ``warn`` is
    told so in one line.
    """
    key = swarm_key(read_key_file(path) if path else None, env, passphrase)
    loose = loose_permissions(path) if path else None
    if loose is not None:
        warn(loose)
    return key


def load_operator_root(path: str | None, env: Mapping[str, str]) -> bytes | None:
    """The root key of operator commands: ``$ANTIJAM_OPERATOR_KEY`` where set, else the swarm key."""
    if env.get(OPERATOR_KEY_ENV):
        return parse_key(env[OPERATOR_KEY_ENV].encode("utf-8", "replace"), f"${OPERATOR_KEY_ENV}")
    return load_swarm_key(path, env)
