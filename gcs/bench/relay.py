"""A lossy UDP relay between a ground station and one vehicle, for upload benchmarks.

The GCS sends to ``relay.port``; the relay forwards to the vehicle's port from its own
socket and forwards the vehicle's answers back to whoever last sent to it. Each
datagram is dropped with probability ``loss`` in each direction (seeded), on a thread
that is stopped by ``close()``.
"""
from __future__ import annotations

import random
import selectors
import socket
import threading


class LossyRelay:
    """Drops ``loss`` of the datagrams each way between 127.0.0.1:``port`` and ``target``."""

    def __init__(self, target: tuple[str, int], loss: float, seed: int = 0) -> None:
        if not 0.0 <= loss < 1.0:
            raise ValueError(f"loss must be in [0, 1), got {loss}")
        self.target, self.loss = target, loss
        self.rng = random.Random(seed)
        self.front = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.front.bind(("127.0.0.1", 0))
        self.back = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.back.bind(("127.0.0.1", 0))
        self.port = self.front.getsockname()[1]
        self.client: tuple[str, int] | None = None
        self.passed = self.dropped = 0
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._run, name="lossy-relay", daemon=True)
        self._thread.start()

    def _run(self) -> None:
        sel = selectors.DefaultSelector()
        sel.register(self.front, selectors.EVENT_READ)
        sel.register(self.back, selectors.EVENT_READ)
        while not self._stop.is_set():
            for key, _ in sel.select(0.05):
                try:
                    data, addr = key.fileobj.recvfrom(65535)  # type: ignore[union-attr]
                except OSError:
                    continue
                if key.fileobj is self.front:
                    self.client, out, dest = addr, self.back, self.target
                elif self.client is not None:
                    out, dest = self.front, self.client
                else:
                    continue
                if self.rng.random() < self.loss:
                    self.dropped += 1
                    continue
                self.passed += 1
                try:
                    out.sendto(data, dest)
                except OSError:
                    pass
        sel.close()

    def close(self) -> None:
        self._stop.set()
        self._thread.join(timeout=2.0)
        self.front.close()
        self.back.close()
