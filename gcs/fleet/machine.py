"""The shape every per-vehicle machine of the fleet shares, and the two things done to many.

A machine (a mission transfer, a command with its retries, a mode change) takes
``handle_message(msg, now)`` and ``handle_timer(now)``, each returning the messages to
send; ``next_timer()`` says when it wants ``handle_timer`` (wall s, None: never). The
fleet keeps one per vehicle in a dict by sysid; ``fire_due`` runs the due ones' timers and
``earliest`` tells the fleet's next timer.
"""
from __future__ import annotations

from collections.abc import Iterable, Iterator, Mapping
from typing import Any, Protocol

Out = list[tuple[int, Any]]  # (sysid to send to, MAVLink message)


class Machine(Protocol):
    def handle_timer(self, now: float) -> list[Any]: ...

    def next_timer(self) -> float | None: ...


def fire_due(machines: Mapping[int, Machine], now: float) -> Iterator[tuple[int, Out]]:
    """For each machine whose timer is due at ``now``: its sysid and what its timer sends.
    Iterates over a copy, so the caller may drop a machine that finished."""
    for sysid, m in list(machines.items()):
        due = m.next_timer()
        if due is not None and now >= due:
            yield sysid, [(sysid, msg) for msg in m.handle_timer(now)]


def earliest(machines: Iterable[Machine]) -> float | None:
    """The soonest timer among ``machines`` (None: none wants one)."""
    return min((t for m in machines if (t := m.next_timer()) is not None), default=None)
