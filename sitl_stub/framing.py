"""Where MAVLink frames may sit in one datagram, found without pymavlink's byte-by-byte resync.

pymavlink's robust parser skips junk one byte at a time in Python; a flood of random
datagrams would spend most of the stub's time there. Here candidate frame starts are
found with ``bytes.find`` (C speed) and each candidate is cut to the length its header
announces, so pymavlink only ever decodes one whole frame at a time. Pure, no I/O.
"""
from __future__ import annotations

V2_MAGIC, V1_MAGIC = 0xFD, 0xFE  # first byte of a MAVLink 2 / MAVLink 1 frame
V2_OVERHEAD = 12  # header (10) + CRC (2)
V1_OVERHEAD = 8  # header (6) + CRC (2)
SIGNATURE_LEN = 13  # link id, timestamp, signature (MAVLink 2, incompat flag 0x01)
IFLAG_SIGNED = 0x01
MAX_CANDIDATES = 16  # frame starts tried per datagram: bounds the work a crafted datagram costs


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


def crc_index(frame: bytes) -> int:
    """Where the 2-byte CRC of one whole frame starts (it covers ``frame[1:crc_index]`` + CRC extra)."""
    signed = frame[0] == V2_MAGIC and frame[2] & IFLAG_SIGNED
    return len(frame) - 2 - (SIGNATURE_LEN if signed else 0)
