"""``antijam keygen [FILE]``: make a swarm key in one command.

Writes 32 random bytes as 64 hex digits to FILE (default ``swarm.key``), readable by its
owner only (mode 0600), and refuses to overwrite a key (``--force`` to replace it: every
vehicle and GCS holding the old one must be given the new). The key does two things at
once (docs/MAVLINK.md, "Signing"): it signs MAVLink 2 frames, so with it the GCS signs
every frame it sends and, with ``require_signing``, refuses unsigned ones; and it
authenticates operator commands (``antijam command``). The key is never printed; its id
(a hash) is, to tell keys apart.
"""
from __future__ import annotations

import argparse
import hashlib
import os
import secrets
from pathlib import Path

from gcs.cli import CliError

KEY_BYTES = 32  # MAVLink 2 signing: a 32-byte secret key


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("file", nargs="?", default="swarm.key", help="where to write the key (default swarm.key)")
    parser.add_argument("--force", action="store_true", help="replace an existing key file")


def key_id(key: bytes) -> str:
    """8 hex digits naming a key without showing it (as ``SigningConfig``'s repr)."""
    return hashlib.sha256(key).hexdigest()[:8]


def write_key(path: Path, force: bool = False) -> bytes:
    """A fresh key written to ``path`` as hex, mode 0600; returns the key."""
    key = secrets.token_bytes(KEY_BYTES)
    flags = os.O_WRONLY | os.O_CREAT | (os.O_TRUNC if force else os.O_EXCL)
    try:
        fd = os.open(path, flags, 0o600)
    except FileExistsError:
        raise CliError(f"{path}: a key is there already (--force replaces it)") from None
    except OSError as e:
        raise CliError(f"{path}: cannot write: {e.strerror}") from None
    with os.fdopen(fd, "w", encoding="ascii") as f:
        f.write(key.hex() + "\n")
    os.chmod(path, 0o600)  # also when --force replaced a file with wider permissions
    return key


def run(args: argparse.Namespace) -> int:
    path = Path(args.file)
    key = write_key(path, args.force)
    print(f"wrote swarm key {key_id(key)} to {path} (mode 0600)")
    print(f"  GCS config: signing_key_file = \"{path}\"  (signs every MAVLink frame it sends; "
          "require_signing = true refuses unsigned ones)")
    print(f"  stub: antijam sitl --signing-key-file {path}    operator: antijam command --key-file {path} hold")
    return 0
