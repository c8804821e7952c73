"""Join a GCS-side transfer and a vehicle-side machine through a lossy in-memory link.

Like h11's ``ConnectionPair``: real MAVLink 2 bytes (packed by pymavlink with each
side's system/component id and parsed back), seeded loss, duplication and jitter each
way, and a fake clock that jumps to the next delivery or timer. No sockets, no sleeps.
"""
from __future__ import annotations

import heapq
import random
from dataclasses import dataclass, field
from typing import Any, Iterable

from gcs.protocol.mission_types import DIALECT

GCS_IDS = (255, 190)


def stamp(msg: Any, system_id: int, component_id: int) -> Any:
    """``msg`` as a receiver decodes it after ``(system_id, component_id)`` sent it."""
    mav = DIALECT.MAVLink(None, srcSystem=system_id, srcComponent=component_id)
    decoded = DIALECT.MAVLink(None).parse_buffer(msg.pack(mav))
    assert decoded is not None and len(decoded) == 1
    return decoded[0]


@dataclass
class Link:
    """One direction of a radio link: packs, drops, duplicates, delays, parses."""

    system_id: int
    component_id: int
    loss: float = 0.0
    seed: int = 0
    latency_s: float = 0.01
    jitter_s: float = 0.0
    duplicate: float = 0.0
    drop_first: int = 0  # drop this many messages first, whatever the seed says
    sent: int = 0
    dropped: int = 0
    log: list[str] = field(default_factory=list)

    def __post_init__(self) -> None:
        self._rng = random.Random(self.seed)
        self._mav = DIALECT.MAVLink(None, srcSystem=self.system_id, srcComponent=self.component_id)
        self._parser = DIALECT.MAVLink(None)
        self._queue: list[tuple[float, int, bytes]] = []
        self._n = 0

    def send(self, msgs: Iterable[Any], now: float) -> None:
        """Put messages on the air at ``now``."""
        for msg in msgs:
            data = msg.pack(self._mav)
            self._mav.seq = (self._mav.seq + 1) % 256  # what MAVLink.send() does after pack
            self.sent += 1
            self.log.append(msg.get_type())
            if self.drop_first > 0 or self._rng.random() < self.loss:
                self.drop_first = max(0, self.drop_first - 1)
                self.dropped += 1
                continue
            copies = 2 if self._rng.random() < self.duplicate else 1
            for _ in range(copies):
                at = now + self.latency_s + self._rng.random() * self.jitter_s
                self._n += 1
                heapq.heappush(self._queue, (at, self._n, data))

    def next_delivery(self) -> float | None:
        """When the next message lands, or None."""
        return self._queue[0][0] if self._queue else None

    def deliver(self, now: float) -> list[Any]:
        """Messages that have landed by ``now``, decoded."""
        out: list[Any] = []
        while self._queue and self._queue[0][0] <= now:
            _, _, data = heapq.heappop(self._queue)
            out.extend(self._parser.parse_buffer(data) or [])
        return out


class Pair:
    """A GCS transfer against a vehicle-side machine (e.g. ``MissionServer``)."""

    def __init__(
        self, vehicle: Any, loss_up: float = 0.0, loss_down: float = 0.0, seed: int = 0,
        latency_s: float = 0.01, jitter_s: float = 0.0, duplicate: float = 0.0,
        gcs_ids: tuple[int, int] = GCS_IDS, now: float = 1000.0,
    ) -> None:
        self.vehicle = vehicle
        self.now = now
        self.up = Link(*gcs_ids, loss=loss_up, seed=seed, latency_s=latency_s,
                       jitter_s=jitter_s, duplicate=duplicate)
        self.down = Link(vehicle.system_id, vehicle.component_id, loss=loss_down, seed=seed + 7919,
                         latency_s=latency_s, jitter_s=jitter_s, duplicate=duplicate)
        self.vehicle_events: list[Any] = []

    def _next_time(self, client: Any) -> float | None:
        times = [self.up.next_delivery(), self.down.next_delivery(),
                 client.next_timer(), self.vehicle.next_timer()]
        due = [t for t in times if t is not None]
        return min(due) if due else None

    def step(self, client: Any) -> bool:
        """Advance the clock to the next thing that happens; False when nothing is left."""
        t = self._next_time(client)
        if t is None:
            return False
        self.now = max(self.now, t)
        for msg in self.up.deliver(self.now):
            self.down.send(self.vehicle.handle_message(msg, self.now), self.now)
        if (vt := self.vehicle.next_timer()) is not None and vt <= self.now:
            self.down.send(self.vehicle.handle_timer(self.now), self.now)
        for msg in self.down.deliver(self.now):
            self.up.send(client.handle_message(msg, self.now), self.now)
        if (ct := client.next_timer()) is not None and ct <= self.now:
            self.up.send(client.handle_timer(self.now), self.now)
        self.vehicle_events.extend(self.vehicle.poll_events())
        return True

    def run(self, client: Any, limit_s: float = 300.0) -> list[Any]:
        """Start ``client`` and step until it is done and the air is quiet; its events."""
        start = self.now
        self.up.send(client.start(self.now), self.now)
        events: list[Any] = []
        while self.now - start < limit_s:
            quiet = self.up.next_delivery() is None and self.down.next_delivery() is None
            if client.done and quiet:
                break
            if not self.step(client):
                break
            events.extend(client.poll_events())
        events.extend(client.poll_events())
        return events
