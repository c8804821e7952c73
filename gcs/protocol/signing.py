"""MAVLink 2 message signing: the swarm key, and applying it to a pymavlink ``MAVLink``.

Rules for this module: no sockets, no clocks (callers pass ``now_unix_s``), and the key
never leaves it in text: not in a log line, a repr, or an exception message. No file is
read here either: a program's edge reads the key file and hands its bytes to ``swarm_key``
(the GCS: ``gcs.edge.keys.load_swarm_key``; the stub: ``sitl_stub.__main__``).

The signing spec (mavlink.io "Message Signing"): a signed frame carries a link id, a
48-bit timestamp in 10 us units since 2015-01-01 00:00 UTC and the first 6 bytes of
SHA-256(key + header + payload + CRC + link id + timestamp). A receiver keeps the last
timestamp of each (link id, sysid, compid) stream and refuses one that does not move
forward (a replay), and a new stream more than a minute older than its own clock.

``configure`` installs a stricter check than pymavlink's own ``check_signature``: the
signature is verified *before* the stream's timestamp is recorded, so a forged frame
can neither push a stream's timestamp into the future (locking out its real sender)
nor grow the table of streams.
"""
from __future__ import annotations

import hashlib
import hmac
from collections.abc import Callable, Mapping
from dataclasses import dataclass, field
from typing import Any

KEY_ENV = "ANTIJAM_SWARM_KEY"  # 64 hex digits
PASSPHRASE_ENV = "ANTIJAM_SWARM_PASSPHRASE"  # hashed with SHA-256, as MAVProxy's ``signing setup``
KEY_BYTES = 32  # MAVLink 2 secret key length (SETUP_SIGNING.secret_key)
EPOCH_UNIX_S = 1420070400  # 2015-01-01 00:00:00 UTC, the signing timestamp's origin
TICKS_PER_S = 100_000  # the signing timestamp counts 10 us units
NEW_STREAM_SLACK_TICKS = 60 * TICKS_PER_S  # a new stream may be at most one minute behind (spec)
SIGNATURE_LEN = 13  # link id (1) + timestamp (6) + signature (6)
# Accepted unsigned even where signing is required, by an autopilot: RADIO_STATUS (109) and
# RADIO (166) come from the radio modem, which cannot sign (the spec's example; ArduPilot does
# so). A ground station gives them nothing (``SigningConfig.unsigned_ids``): the GCS uses no
# radio frame, and an unsigned frame that carries a vehicle's sysid is anyone's (issue 13).
UNSIGNED_ALLOWED_IDS = frozenset({109, 166})


class SigningKeyError(ValueError):
    """Bad key material; one line naming the file or variable, never the key."""


@dataclass(frozen=True)
class SigningConfig:
    """How one MAVLink endpoint signs.

    ``key``: the 32-byte swarm secret. ``require``: refuse unsigned and badly signed
    frames (except ``unsigned_ids``); otherwise accept them and sign what is
    sent. ``link_id``: the link id (0..255) stamped into outgoing signatures.
    ``unsigned_ids``: message ids let through unsigned where signing is required.
    """

    key: bytes = field(repr=False)
    require: bool = False
    link_id: int = 0
    unsigned_ids: frozenset[int] = UNSIGNED_ALLOWED_IDS

    def __post_init__(self) -> None:
        if not isinstance(self.key, bytes) or len(self.key) != KEY_BYTES:
            raise SigningKeyError(f"signing key must be {KEY_BYTES} bytes")
        if not 0 <= self.link_id <= 255:
            raise SigningKeyError(f"link_id must be 0..255, got {self.link_id}")

    def __repr__(self) -> str:
        return f"SigningConfig(key=<{KEY_BYTES} bytes, id {self.key_id}>, require={self.require}, link_id={self.link_id})"

    @property
    def key_id(self) -> str:
        """A short public name for the key (8 hex digits of its SHA-256), safe to log."""
        return hashlib.sha256(b"antijam key id" + self.key).hexdigest()[:8]


@dataclass
class SigningStats:
    """What the signature check saw on one receiving ``MAVLink`` (frames)."""

    good: int = 0  # validly signed, fresh
    bad_signature: int = 0  # signed, but not with this key (or altered)
    replayed: int = 0  # validly signed, timestamp not newer than its stream's (or a stale new stream)
    unsigned: int = 0  # no signature, refused
    unsigned_allowed: int = 0  # unsigned (or failed a check) but let through
    _failed: bool = field(default=False, repr=False)  # the last signed frame failed its check

    def as_dict(self) -> dict[str, int]:
        """The counters by name."""
        return {"good_signature": self.good, "bad_signature": self.bad_signature, "replayed": self.replayed,
                "unsigned": self.unsigned, "unsigned_allowed": self.unsigned_allowed}


# --- the key ----------------------------------------------------------------------------

def key_from_passphrase(passphrase: str) -> bytes:
    """The 32-byte key MAVProxy's ``signing setup PASSPHRASE`` makes: SHA-256 of the UTF-8 text."""
    return hashlib.sha256(passphrase.encode("utf-8")).digest()


def parse_key(data: bytes, where: str) -> bytes:
    """A key from 64 hex digits (surrounding whitespace allowed) or 32 raw bytes; ``where`` names the source."""
    try:
        key = bytes.fromhex(data.strip().decode("ascii"))
    except (UnicodeDecodeError, ValueError):
        if len(data) == KEY_BYTES:
            return bytes(data)  # a raw binary key file
        raise SigningKeyError(f"{where}: not a swarm key: expected {2 * KEY_BYTES} hex digits "
                              f"or {KEY_BYTES} raw bytes") from None
    if len(key) != KEY_BYTES:  # hex text is read as hex, whatever its length: no silent guess
        raise SigningKeyError(f"{where}: swarm key is {len(key)} bytes, expected {KEY_BYTES}")
    return key


def swarm_key(key_file: tuple[str, bytes] | None, env: Mapping[str, str],
              passphrase: str | None = None) -> bytes | None:
    """The swarm's 32-byte signing key, or None when none is configured.

    In order: ``key_file``, the file's name and the bytes its reader read (64 hex digits,
    or 32 raw bytes); ``passphrase`` (hashed as MAVProxy does); ``$ANTIJAM_SWARM_KEY``
    (64 hex digits); ``$ANTIJAM_SWARM_PASSPHRASE``. Raises ``SigningKeyError`` naming the
    source. Pure, so that the GCS and the stub, which read the file each at its own edge,
    choose the key by one rule.
    """
    if key_file is not None:
        path, data = key_file
        return parse_key(data, f"key file {path}")
    if passphrase is not None:
        if not passphrase:
            raise SigningKeyError("signing passphrase is empty")
        return key_from_passphrase(passphrase)
    if env.get(KEY_ENV):
        return parse_key(env[KEY_ENV].encode("utf-8", "replace"), f"${KEY_ENV}")
    if env.get(PASSPHRASE_ENV):
        return key_from_passphrase(env[PASSPHRASE_ENV])
    return None


def unreadable_key_file(path: str, error: OSError) -> SigningKeyError:
    """The one-line error for a key file its reader could not read: the reason, never a byte of it."""
    return SigningKeyError(f"key file {path}: {error.strerror or type(error).__name__}")


# --- timestamps ---------------------------------------------------------------------------

def timestamp_ticks(now_unix_s: float) -> int:
    """The signing timestamp for wall time ``now_unix_s`` (10 us units since 2015-01-01)."""
    return max(0, int((now_unix_s - EPOCH_UNIX_S) * TICKS_PER_S))


def advance(mav: Any, now_unix_s: float) -> None:
    """Move ``mav``'s signing clock up to the wall clock (it never goes back).

    pymavlink only adds one tick per frame sent; a long-running endpoint that does not
    advance falls behind the wall clock, and a peer that starts later would refuse its
    stream as more than a minute old.
    """
    ts = timestamp_ticks(now_unix_s)
    if mav.signing.timestamp < ts:
        mav.signing.timestamp = ts


# --- applying it ---------------------------------------------------------------------------

def configure(mav: Any, cfg: SigningConfig, now_unix_s: float,
              streams: dict[tuple[int, int, int], int] | None = None,
              stats: SigningStats | None = None) -> SigningStats:
    """Sign everything ``mav`` sends and check what it parses, as ``cfg`` says; returns its counters.

    ``mav`` is a pymavlink ``MAVLink`` object (``dialects.v20``). Its clock starts at
    ``now_unix_s``; call ``advance`` as time goes on. ``streams``: a replay table
    (link id, sysid, compid) -> last timestamp to share with other ``MAVLink`` objects:
    one table for every link of an endpoint, so that a frame captured on one link is a
    replay on every other (the spec keeps one table per system, not per port). ``stats``:
    counters to go on with (a link reopened keeps its counts).
    """
    stats = stats if stats is not None else SigningStats()
    s = mav.signing
    if streams is not None:
        s.stream_timestamps = streams
    s.secret_key = cfg.key
    s.link_id = cfg.link_id
    s.sign_outgoing = True
    s.timestamp = max(s.timestamp, timestamp_ticks(now_unix_s))
    s.allow_unsigned_callback = _unsigned_policy(cfg.require, stats, cfg.unsigned_ids)
    mav.check_signature = _checker(mav, stats)  # the instance attribute shadows pymavlink's method
    return stats


def _unsigned_policy(require: bool, stats: SigningStats, exempt: frozenset[int]) -> Callable[[Any, int], bool]:
    """pymavlink's ``allow_unsigned_callback``: asked for unsigned frames and for failed signatures."""

    def allow(mav: Any, msg_id: int) -> bool:
        failed, stats._failed = stats._failed, False
        ok = not require or msg_id in exempt
        if ok:
            stats.unsigned_allowed += 1
        elif not failed:
            stats.unsigned += 1  # a failed signature was already counted by its reason
        return ok

    return allow


def _checker(mav: Any, stats: SigningStats) -> Callable[[bytearray, int, int], bool]:
    def check_signature(msgbuf: bytearray, src_system: int, src_component: int) -> bool:
        ok = verify(mav.signing, msgbuf, src_system, src_component, stats)
        stats._failed = not ok
        return ok

    return check_signature


def verify(signing: Any, msgbuf: bytearray, src_system: int, src_component: int, stats: SigningStats) -> bool:
    """Check one signed frame against ``signing`` (pymavlink ``MAVLinkSigning``); counts the outcome.

    Signature first, then freshness: only a frame signed with the key moves its stream's
    timestamp and the local clock.
    """
    if len(msgbuf) < SIGNATURE_LEN + 12:
        stats.bad_signature += 1
        return False
    expected = hashlib.sha256(signing.secret_key + bytes(msgbuf[:-6])).digest()[:6]
    if not hmac.compare_digest(expected, bytes(msgbuf[-6:])):
        stats.bad_signature += 1
        return False
    link_id = msgbuf[-SIGNATURE_LEN]
    timestamp = int.from_bytes(msgbuf[-12:-6], "little")
    stream = (link_id, src_system, src_component)
    last = signing.stream_timestamps.get(stream)
    if (timestamp <= last) if last is not None else (timestamp + NEW_STREAM_SLACK_TICKS < signing.timestamp):
        stats.replayed += 1
        return False
    signing.stream_timestamps[stream] = timestamp
    signing.timestamp = max(signing.timestamp, timestamp)
    stats.good += 1
    return True
