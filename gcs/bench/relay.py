"""A lossy, slow UDP relay between a ground station and one vehicle, for upload benchmarks.

The GCS sends to ``relay.port``; the relay forwards to the vehicle's port from its own
socket and forwards the vehicle's answers back to whoever last sent to it. Each
datagram is dropped with probability ``loss`` in each direction (seeded) and the rest
are held ``delay_s`` (one way, in order: a radio link or a satellite hop), on a thread
that is stopped by ``close()``.
"""
from __future__ import annotations

import heapq
import random
import selectors
import socket
import threading
import time

IDLE_WAIT_S = 0.05  # longest select() wait with nothing held (s)


class LossyRelay:
    """Drops ``loss`` of the datagrams each way between 127.0.0.1:``port`` and ``target``
    and delays the others by ``delay_s`` (s, one way)."""

    def __init__(self, target: tuple[str, int], loss: float, seed: int = 0, delay_s: float = 0.0) -> None:
        if not 0.0 <= loss < 1.0:
            raise ValueError(f"loss must be in [0, 1), got {loss}")
        if not 0.0 <= delay_s < 10.0:
            raise ValueError(f"delay_s must be in [0, 10) s, got {delay_s}")
        self.target, self.loss, self.delay_s = target, loss, delay_s
        self.rng = random.Random(seed)
        self.front = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.front.bind(("127.0.0.1", 0))
        self.back = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.back.bind(("127.0.0.1", 0))
        self.port = self.front.getsockname()[1]
        self.client: tuple[str, int] | None = None
        self.passed = self.dropped = 0
        self._held: list[tuple[float, int, socket.socket, bytes, tuple[str, int]]] = []
        self._n = 0
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._run, name="lossy-relay", daemon=True)
        self._thread.start()

    def _run(self) -> None:
        sel = selectors.DefaultSelector()
        sel.register(self.front, selectors.EVENT_READ)
        sel.register(self.back, selectors.EVENT_READ)
        while not self._stop.is_set():
            wait = IDLE_WAIT_S if not self._held else min(max(self._held[0][0] - time.monotonic(), 0.0), IDLE_WAIT_S)
            for key, _ in sel.select(wait):
                self._receive(key.fileobj)  # type: ignore[arg-type]
            self._release(time.monotonic())
        sel.close()

    def _receive(self, sock: socket.socket) -> None:
        try:
            data, addr = sock.recvfrom(65535)
        except OSError:
            return
        if sock is self.front:
            self.client, out, dest = addr, self.back, self.target
        elif self.client is not None:
            out, dest = self.front, self.client
        else:
            return
        if self.rng.random() < self.loss:
            self.dropped += 1
            return
        self.passed += 1
        self._n += 1
        heapq.heappush(self._held, (time.monotonic() + self.delay_s, self._n, out, data, dest))

    def _release(self, now: float) -> None:
        while self._held and self._held[0][0] <= now:
            _, _, out, data, dest = heapq.heappop(self._held)
            try:
                out.sendto(data, dest)
            except OSError:
                pass

    def close(self) -> None:
        self._stop.set()
        self._thread.join(timeout=2.0)
        self.front.close()
        self.back.close()
