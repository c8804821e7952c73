"""Where MAVLink frames sit in one datagram, found at C speed, and a cheap check of each.

Rules for this module: pure functions of bytes, no I/O, no clock. pymavlink's robust
parser resyncs on junk one byte at a time in Python and hands over frames of unknown
message ids without any CRC check (it has no CRC extra for them), so random datagrams
get through about half the time. Here candidate frame starts are found with
``bytes.find``, each is cut to the length its header announces, and a frame is only
decoded when its id is known and its CRC matches (``screen``). Shared by the GCS's
links and the stub's vehicles.
"""
from __future__ import annotations

from collections.abc import Callable, Mapping
from typing import Any

V2_MAGIC, V1_MAGIC = 0xFD, 0xFE  # first byte of a MAVLink 2 / MAVLink 1 frame
V2_OVERHEAD = 12  # header (10) + CRC (2)
V1_OVERHEAD = 8  # header (6) + CRC (2)
SIGNATURE_LEN = 13  # link id, timestamp, signature (MAVLink 2, incompat flag 0x01)
IFLAG_SIGNED = 0x01
MAX_CANDIDATES = 16  # frame starts tried per datagram: bounds what a crafted datagram costs


def next_start(buf: bytes, pos: int) -> int:
    """Index of the first 0xFD or 0xFE at or after ``pos``, or -1."""
    v2, v1 = buf.find(b"\xfd", pos), buf.find(b"\xfe", pos)
    return v1 if v2 < 0 else v2 if v1 < 0 else min(v1, v2)


def frame_end(buf: bytes, pos: int) -> int | None:
    """End index of the frame whose header starts at ``pos``, or None if the datagram ends first."""
    if buf[pos] == V2_MAGIC:
        if pos + 3 > len(buf):
            return None
        end = pos + V2_OVERHEAD + buf[pos + 1] + (SIGNATURE_LEN if buf[pos + 2] & IFLAG_SIGNED else 0)
    else:
        if pos + 2 > len(buf):
            return None
        end = pos + V1_OVERHEAD + buf[pos + 1]
    return end if end <= len(buf) else None


def msg_id(frame: bytes) -> int:
    """The message id of one whole frame (as cut by ``frame_end``)."""
    if frame[0] == V2_MAGIC:
        return frame[7] | frame[8] << 8 | frame[9] << 16
    return frame[5]


def src_system(frame: bytes) -> int:
    """The sender's system id of one whole frame."""
    return frame[5] if frame[0] == V2_MAGIC else frame[3]


def crc_index(frame: bytes) -> int:
    """Where the 2-byte CRC of one whole frame starts (it covers ``frame[1:crc_index]`` + CRC extra)."""
    signed = frame[0] == V2_MAGIC and frame[2] & IFLAG_SIGNED
    return len(frame) - 2 - (SIGNATURE_LEN if signed else 0)


def screen(frame: bytes, classes: Mapping[int, Any], crc: Callable[[bytes], int]) -> str | None:
    """Why a whole frame cannot be a valid message ("unknown_msgid", "bad_crc"), or None.

    ``classes``: message id -> pymavlink message class (for its ``crc_extra``); ``crc``:
    the MAVLink X.25 CRC of some bytes (``lambda b: x25crc(b).crc`` with pymavlink)."""
    cls = classes.get(msg_id(frame))
    if cls is None:
        return "unknown_msgid"
    size = cls.unpacker.size  # the whole payload; MAVLink 2 may trim trailing zeros, never add
    if frame[1] > size or frame[1] == 0 and frame[0] == V1_MAGIC:
        return "bad_crc"  # a length this id cannot have: the CRC could not match either
    at = crc_index(frame)
    if crc(frame[1:at] + bytes((cls.crc_extra,))) != int.from_bytes(frame[at:at + 2], "little"):
        return "bad_crc"
    return None


def split(datagram: bytes, check: Callable[[bytes], str | None]) -> tuple[list[bytes], list[str]]:
    """The frames of one datagram that ``check`` passes, and the reasons of those it did not.

    ``check(frame) -> reason | None`` is called on each candidate whole frame (at most
    ``MAX_CANDIDATES``). Junk before the first frame (or no frame at all) is
    "malformed"; a frame that runs past the datagram's end is "truncated". After a
    frame that failed its check the search goes on one byte later, so a frame hidden
    inside junk is still found; after a whole frame it goes on at its end.
    """
    good: list[bytes] = []
    reasons: list[str] = []
    pos = next_start(datagram, 0)
    if pos != 0:
        reasons.append("malformed")
    for _ in range(MAX_CANDIDATES):
        if pos < 0:
            break
        end = frame_end(datagram, pos)
        if end is None:
            reasons.append("truncated")
            pos = next_start(datagram, pos + 1)
            continue
        frame = datagram[pos:end]
        reason = check(frame)
        if reason is None:
            good.append(frame)
        else:
            reasons.append(reason)
        pos = next_start(datagram, end if reason in WHOLE_FRAME_REASONS else pos + 1)
    return good, reasons


# A frame refused for one of these was whole and genuine in shape: the search resumes at its end.
WHOLE_FRAME_REASONS = frozenset({None, "unknown_msgid", "bad_source", "fake_vehicle", "absurd_values",
                                 "unsigned", "bad_signature", "replayed", "signature"})
