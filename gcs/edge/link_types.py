"""What a link is made of besides its socket: its counters, its signing settings, its errors.

Split from ``gcs.edge.link`` (which re-exports them) to keep that module to the reading
and writing; nothing here does I/O.
"""
from __future__ import annotations

from collections.abc import Callable, Mapping
from dataclasses import dataclass, field

from gcs.protocol import signing
from gcs.protocol.hostile import HostileCounters

FrameHook = Callable[[bytes, float, bool], None]


class LinkError(RuntimeError):
    """An endpoint that cannot be opened; one line naming it."""


@dataclass
class LinkStats:
    """What one link carried (frames) and refused (``hostile``, by kind)."""

    frames_in: int = 0
    frames_out: int = 0
    bad_frames: int = 0  # every frame or datagram refused, whatever the reason
    send_errors: int = 0
    datagrams: int = 0  # UDP datagrams read
    capped_polls: int = 0  # polls that left datagrams waiting (the per-poll bound was hit)
    downs: int = 0  # times a stream link went down
    reconnects: int = 0  # times it was reopened
    hostile: HostileCounters = field(default_factory=HostileCounters)

    def refuse(self, reason: str) -> None:
        self.bad_frames += 1
        self.hostile.count(reason)


@dataclass(frozen=True)
class LinkSigning:
    """Signing for a set of links: one swarm key, required everywhere or on some links."""

    key: bytes = field(repr=False)
    require: bool = False
    require_on: Mapping[str, bool] = field(default_factory=dict)  # link label -> require (overrides)
    link_id: int = 0

    def __repr__(self) -> str:
        return f"LinkSigning(key=<hidden>, require={self.require}, require_on={dict(self.require_on)})"

    def for_link(self, label: str, index: int = 0) -> signing.SigningConfig:
        """Link ``index``'s signing: its own link id, and no unsigned exemption (module docstring)."""
        return signing.SigningConfig(self.key, self.require_on.get(label, self.require),
                                     (self.link_id + index) % 256, frozenset())
