"""What ``antijam watch`` knows and shows: a pure state fed with validated payloads.

``WatchState.apply`` takes one payload (or one liveliness change) and returns the
alerts it raised; ``render`` draws the state as plain text (the command adds the
ANSI redraw). No zenoh, no clock: times come in as arguments.
"""
from __future__ import annotations

from collections import deque
from dataclasses import dataclass, field

from gcs.edge.payloads import AnyPayload, EstimatePayload, Plan, Status, Telemetry

# A vehicle whose link is lost while it measured more than this was jammed (paper's P_tau).
JAMMED_P = 0.5
MAX_ALERTS = 8


@dataclass
class WatchState:
    """The latest of everything heard from one swarm."""

    swarm: str = "default"
    telemetry: dict[int, Telemetry] = field(default_factory=dict)
    heard_at: dict[int, float] = field(default_factory=dict)  # watcher's clock (s)
    plans: dict[int, Plan] = field(default_factory=dict)
    estimate: EstimatePayload | None = None
    status: Status | None = None
    alive: set[int] = field(default_factory=set)
    gcs_alive: bool = False
    alerts: deque[str] = field(default_factory=lambda: deque(maxlen=MAX_ALERTS))
    received: int = 0

    def apply(self, payload: AnyPayload, now: float) -> list[str]:
        """Take one payload received at watcher time ``now`` (s); return the new alerts."""
        self.received += 1
        new: list[str] = []
        if isinstance(payload, Telemetry):
            new = self._on_telemetry(payload, now)
        elif isinstance(payload, Plan):
            self.plans[payload.sysid] = payload
        elif isinstance(payload, EstimatePayload):
            self.estimate = payload
        elif isinstance(payload, Status):
            new = [a for a in payload.alerts if a not in self.alerts]
            self.status = payload
        self.alerts.extend(new)
        return new

    def _on_telemetry(self, p: Telemetry, now: float) -> list[str]:
        old = self.telemetry.get(p.sysid)
        self.telemetry[p.sysid] = p
        self.heard_at[p.sysid] = now
        if old is not None and old.link == p.link:
            return []
        if p.link == "lost":
            jammed = p.p > JAMMED_P
            return [f"t={p.t:.1f}s vehicle {p.sysid} {'JAMMED' if jammed else 'LOST'} (P={p.p:.2f}, link lost)"]
        if p.link == "degraded":
            return [f"t={p.t:.1f}s vehicle {p.sysid} degraded (P={p.p:.2f}, loss {p.link_loss:.0%})"]
        if old is not None:
            return [f"t={p.t:.1f}s vehicle {p.sysid} link back ok"]
        return []

    def presence(self, who: str, alive: bool) -> list[str]:
        """A liveliness change: ``who`` is ``"gcs"`` or ``"vehicle/<sysid>"``; return alerts."""
        new: list[str] = []
        if who == "gcs":
            if alive != self.gcs_alive:
                new.append("GCS up" if alive else "GCS gone")
            self.gcs_alive = alive
        elif who.startswith("vehicle/") and who[8:].isdigit():
            sysid = int(who[8:])
            if alive:
                self.alive.add(sysid)
            elif sysid in self.alive:
                self.alive.discard(sysid)
                new.append(f"vehicle {sysid} gone (no longer live)")
        self.alerts.extend(new)
        return new


def _bar(fraction: float, width: int = 10) -> str:
    n = int(round(max(0.0, min(1.0, fraction)) * width))
    return "#" * n + "." * (width - n)


def _vehicle_line(p: Telemetry, alive: bool, age_s: float) -> str:
    state = "LOST" if p.link == "lost" else ("live" if alive else "gone")
    return (
        f"{p.sysid:>5} {state:<5} {p.link:<8} {p.mode[:8]:<8} {p.x:>8.1f} {p.y:>8.1f} "
        f"{p.p:>5.2f} {p.link_loss:>5.0%} {_bar(p.mission_progress)} {p.mission_seq:>3}/{p.mission_count:<3} {age_s:>5.1f}s"
    )


def _estimate_lines(e: EstimatePayload | None) -> list[str]:
    if e is None:
        return ["estimate: none yet"]
    head = f"estimate at t={e.t:.1f}s" + ("" if e.informative else " (uninformative: no vehicle measures any loss)")
    lines = [head]
    for i, j in enumerate(e.jammers):
        lines.append(
            f"  jammer {i + 1}: x={j.x:8.1f} y={j.y:8.1f} ±{j.pos_std_m:.1f} m   "
            f"r_tau={j.r_tau_m:5.1f} ±{j.r_tau_std_m:.1f} m   A={j.A:.4f}"
        )
    return lines


def render(state: WatchState, now: float) -> str:
    """The whole view as text, at watcher time ``now`` (s)."""
    s = state.status
    head = f"antijam watch — swarm {state.swarm!r}   GCS {'up' if state.gcs_alive else 'DOWN'}"
    if s is not None:
        up = s.uploads
        head += (f"   t={s.t:.1f}s tick {s.tick} ({s.tick_ms:.1f} ms)   lost {s.lost or '-'}   "
                 f"reached {s.reached or '-'}   uploads done {up.get('done', 0)} failed {up.get('failed', 0)}")
    lines = [head, "", "sysid state link     mode            x        y     P  loss progress    item    heard"]
    for sysid in sorted(set(state.telemetry) | state.alive):
        p = state.telemetry.get(sysid)
        if p is None:
            lines.append(f"{sysid:>5} live  (no telemetry yet)")
        else:
            lines.append(_vehicle_line(p, sysid in state.alive, now - state.heard_at.get(sysid, now)))
    if not state.telemetry and not state.alive:
        lines.append("  (no vehicles yet)")
    lines += [""] + _estimate_lines(state.estimate) + ["", "alerts:"]
    lines += [f"  {a}" for a in state.alerts] or ["  none"]
    return "\n".join(lines)
