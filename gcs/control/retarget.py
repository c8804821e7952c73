"""Missions the controller owes outside the threat check: a new target, and slots never sent.

Pure, no clock; both take the controller (``gcs.control.controller.Controller``) as
``tighten.shorter_missions`` does, and run inside its tick. ``apply_retarget`` gives every
vehicle not lost a slot at the operator's new target and an urgent mission; ``send_unsent``
plans the vehicles that were given a slot but no mission (not ready at a retarget, or their
request was dropped during a hold) once they can take one. Moved out of the controller,
which had reached the 400-line limit, unchanged.
"""
from __future__ import annotations

from collections.abc import Sequence
from dataclasses import replace
from typing import Any

from gcs.control.decision import Decision, MissionRequest, VehicleView


def send_unsent(ctl: Any, flying: list[VehicleView], d: Decision) -> list[MissionRequest]:
    """Missions for the vehicles that were given a slot but no mission, once they can take one."""
    for s in [s for s in ctl.unsent if s in ctl.paths or s not in ctl.goals]:
        del ctl.unsent[s]  # given a path meanwhile (a fresh one after a restart), or no slot
    due = [v for v in flying if v.sysid in ctl.unsent and v.ready and not v.busy]
    out: list[MissionRequest] = []
    for reason in sorted({ctl.unsent[v.sysid] for v in due}):
        send = [v for v in due if ctl.unsent[v.sysid] == reason]
        ids = {v.sysid for v in send}
        joint = [v for v in flying if v.ready and (v.sysid in ctl.paths or v.sysid in ids)]
        out += ctl._plan(joint, send, set(), reason, d.alerts)
        for v in send:
            ctl.unsent.pop(v.sysid, None)
    return out


def apply_retarget(ctl: Any, now_s: float, live: list[VehicleView], reason: str,
                   remote: Sequence[tuple[int, float, float]], d: Decision,
                   target_was: tuple[float, float]) -> Decision:
    """New slots at the new target for every vehicle not lost, and a mission for each one
    ready, sent urgently (reposition first: it turns at once, from AUTO or from a hold); the
    others (taking off, restarting) get theirs once ready. When no slots can be given (every
    vehicle lost, the rest of a larger swarm unheard) the old target and slots stay."""
    old = (dict(ctl.goals), set(ctl.arrived), target_was)
    ctl.goals.clear()
    if not live or not ctl._assign_goals(live, remote):
        d.alerts.append(f"{reason}: not applied, no vehicle to send to ({ctl.params.target[0]:.1f}, "
                        f"{ctl.params.target[1]:.1f}); the old slots stay")
        ctl.goals, ctl.arrived = old[0], old[1]
        ctl.params = replace(ctl.params, target=old[2])
        return d
    ctl.arrived.clear()
    ready = [v for v in live if v.ready]
    for v in live:
        if not v.ready:
            ctl.mark_unsent(v.sysid, reason)
    d.uploads = ctl._plan(ready, ready, {v.sysid for v in ready}, reason, d.alerts)
    d.replanned = True
    ctl.replans += 1
    ctl.last_replan_t = now_s
    for r in d.uploads:
        ctl.replanned_at[r.sysid] = now_s
    return d
