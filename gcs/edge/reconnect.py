"""Reopening a stream endpoint (``tcp:``, a serial port) off the I/O thread.

pymavlink's own ``autoreconnect`` reconnects in line: a heartbeat sent while a ``tcp:``
server was down blocked the GCS's I/O thread for 2 s, and the socket it made was never
registered with the selector, so the link stayed deaf (issue 13). Instead a link that
goes down (EOF, reset, a vanished serial device) hands its opener to a ``Reopener``: a
thread that tries again, backing off from ``FIRST_RETRY_S`` to ``MAX_RETRY_S``, until the
endpoint opens or the link is closed. The I/O thread only asks ``take()`` each poll and,
when it returns a connection, registers its new descriptor.
"""
from __future__ import annotations

import threading
from collections.abc import Callable
from typing import Any

FIRST_RETRY_S = 0.1
MAX_RETRY_S = 2.0


class LinkDown(ConnectionError):
    """A stream endpoint closed or failed under a read or write."""


class Reopener:
    """One background attempt to open ``opener()`` again; ``take()`` hands over the result."""

    def __init__(self, opener: Callable[[], Any], label: str) -> None:
        self._opener = opener
        self._lock = threading.Lock()
        self._ready: Any = None
        self._stop = threading.Event()
        self.attempts = 0
        self._thread = threading.Thread(target=self._run, name=f"reopen {label}", daemon=True)
        self._thread.start()

    def _run(self) -> None:
        wait = FIRST_RETRY_S
        while not self._stop.wait(wait):
            self.attempts += 1
            try:
                conn = self._opener()
            except Exception:  # noqa: BLE001 - refused, no such device, ...: try again later
                wait = min(wait * 2.0, MAX_RETRY_S)
                continue
            with self._lock:
                if self._stop.is_set():
                    _close(conn)
                else:
                    self._ready = conn
            return

    def take(self) -> Any:
        """The reopened connection, once (None while it is not open yet)."""
        with self._lock:
            conn, self._ready = self._ready, None
        return conn

    def stop(self) -> None:
        """Give up; a connection opened meanwhile is closed."""
        self._stop.set()
        with self._lock:
            conn, self._ready = self._ready, None
        if conn is not None:
            _close(conn)
        self._thread.join(timeout=MAX_RETRY_S + 5.0)


def _close(conn: Any) -> None:
    try:
        conn.close()
    except Exception:  # noqa: BLE001 - closing a half-open endpoint
        pass
