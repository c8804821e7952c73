"""Reading a flight in progress back: the missions on board, as a restarted GCS finds them.

A GCS killed and started again mid-mission reads each flying vehicle's mission back
(the MAVLink mission download) before its first plan: ``Downloads`` runs one
``MissionDownload`` per vehicle (timeouts sized from its link) in the shape of the
uploader; ``Downloads.adoptable`` turns what came back into ``Adopted`` missions (the
items, the slot and the local-frame path, ``gcs.fleet.plan.MissionPlan.from_items``) or
says why one cannot be flown on; ``adopt`` makes them the controller's and the
uploader's own. What to do with them (slots, holds, restarts) is ``gcs.fleet.takeover``'s.
No I/O here; times are wall seconds (``now``), positions local metres.
"""
from __future__ import annotations

from dataclasses import dataclass
from typing import TYPE_CHECKING, Any

import numpy as np
from numpy.typing import NDArray

from gcs.fleet.events import MissionReadBack, ReadBackFailed
from gcs.fleet.machine import Out, earliest, fire_due
from gcs.fleet.one_command import LinkQuality, transfer_timeouts
from gcs.fleet.plan import items_to_path
from gcs.protocol.mission import DownloadCompleted, DownloadFailed, MissionDownload, MissionItem
from models.world.geo import Home

if TYPE_CHECKING:
    from gcs.control.controller import Controller
    from gcs.fleet.uploader import Uploader

Array = NDArray[np.float64]


@dataclass(frozen=True)
class Adopted:
    """A mission read back from a vehicle: its items, slot (m) and path (M, 2) (m)."""

    sysid: int
    items: tuple[MissionItem, ...]
    goal: tuple[float, float]
    path: Array


class Downloads:
    """Mission downloads from many vehicles at once (the shape of ``gcs.fleet.uploader``)."""

    def __init__(self, own_system: int = 255, own_component: int = 190,
                 link_quality: LinkQuality | None = None) -> None:
        self.own = (own_system, own_component)
        self.link_quality = link_quality or (lambda sysid: (0.1, 0.0))
        self.running: dict[int, MissionDownload] = {}
        self.results: dict[int, tuple[MissionItem, ...] | None] = {}  # None: failed
        self.reasons: dict[int, str] = {}  # why a download failed
        self.tried: set[int] = set()
        self._events: list[MissionReadBack | ReadBackFailed] = []

    def start(self, sysid: int, now: float, comp: int = 1) -> Out:
        """Read ``sysid``'s mission (once per vehicle); returns the messages to send."""
        if sysid in self.tried:
            return []
        self.tried.add(sysid)
        dl = self.running[sysid] = MissionDownload(sysid, comp, *self.own,
                                                   timeouts=transfer_timeouts(*self.link_quality(sysid)))
        return [(sysid, m) for m in dl.start(now)] + self._collect(sysid)

    @property
    def pending(self) -> bool:
        return bool(self.running)

    def handle_message(self, sysid: int, msg: Any, now: float) -> Out:
        dl = self.running.get(sysid)
        if dl is None:
            return []
        return [(sysid, m) for m in dl.handle_message(msg, now)] + self._collect(sysid)

    def handle_timer(self, now: float) -> Out:
        out: Out = []
        for sysid, sent in fire_due(self.running, now):
            out += sent + self._collect(sysid)
        return out

    def next_timer(self) -> float | None:
        return earliest(self.running.values())

    def _collect(self, sysid: int) -> Out:
        for ev in self.running[sysid].poll_events():
            del self.running[sysid]
            if isinstance(ev, DownloadCompleted):
                self.results[sysid] = tuple(ev.items)
                self._events.append(MissionReadBack(sysid, len(ev.items)))
            elif isinstance(ev, DownloadFailed):
                self.results[sysid], self.reasons[sysid] = None, ev.reason
                self._events.append(ReadBackFailed(sysid, ev.reason))
            break
        return []

    def poll_events(self) -> list[MissionReadBack | ReadBackFailed]:
        """Downloads that ended since the last call (their results stay in ``results``)."""
        out, self._events = self._events, []
        return out

    def adoptable(self, home: Home) -> tuple[dict[int, Adopted], dict[int, str]]:
        """The missions that can be flown on (by sysid), and why each other one cannot."""
        good: dict[int, Adopted] = {}
        bad: dict[int, str] = {}
        for sysid, items in sorted(self.results.items()):
            path = items_to_path(items, home) if items is not None else None
            if items is None:
                bad[sysid] = f"download failed: {self.reasons.get(sysid, '?')}"
            elif path is None:
                bad[sysid] = f"no mission of ours on board ({len(items)} items)"
            else:
                good[sysid] = Adopted(sysid, items, (float(path[-1, 0]), float(path[-1, 1])), path)
        return good, bad


def adopt(controller: Controller, uploader: Uploader, missions: dict[int, Adopted], comp: dict[int, int],
          target: tuple[float, float] | None = None) -> None:
    """Make read-back missions the controller's and the uploader's own (version 1 each),
    the formation ``target`` moved to where they fly when given: the vehicles fly on, and
    a later re-plan replaces them in flight. Call between ticks."""
    versions = controller.adopt({s: (a.goal, a.path) for s, a in missions.items()}, target)
    for sysid, a in missions.items():
        uploader.adopt(sysid, list(a.items), versions[sysid], comp.get(sysid, 1))
