"""What ``antijam watch`` knows and shows: a pure state fed with validated payloads.

``WatchState.apply`` takes one payload (or one liveliness change) and returns the
alerts it raised; ``render`` draws the state as plain text that fits the terminal
(80x24 by default: the header stays on the first line, no row wraps; the command adds
the ANSI redraw). No zenoh, no clock: times come in as arguments.

Link alerts have hysteresis, as an operator's alarm panel does: "degraded" and "lost"
are said at once, "link back ok" only once the link has stayed ok for
``LINK_OK_HOLD_S``; a link flickering between degraded and ok gives one alert, not one
a second.
"""
from __future__ import annotations

from collections import deque
from dataclasses import dataclass, field

from gcs.edge.payloads import AnyPayload, EstimatePayload, Plan, Status, Telemetry

# A vehicle whose link is lost while it measured more than this was jammed (paper's P_tau).
JAMMED_P = 0.5
MAX_ALERTS = 8
# A link must stay ok this long (watcher s) before "link back ok" is said.
LINK_OK_HOLD_S = 5.0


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
    shown_link: dict[int, str] = field(default_factory=dict)  # the link state last alerted
    ok_since: dict[int, float] = field(default_factory=dict)  # watcher s the link has been ok since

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
        first = p.sysid not in self.telemetry
        self.telemetry[p.sysid] = p
        self.heard_at[p.sysid] = now
        shown = self.shown_link.get(p.sysid, "ok")
        if p.link == "ok":
            since = self.ok_since.setdefault(p.sysid, now)
            if shown == "ok" or now - since < LINK_OK_HOLD_S:
                return []
            self.shown_link[p.sysid] = "ok"
            return [f"t={p.t:.1f}s vehicle {p.sysid} link back ok"]
        self.ok_since.pop(p.sysid, None)
        if p.link == shown or (p.link == "degraded" and shown == "lost" and not first):
            return []
        self.shown_link[p.sysid] = p.link
        if p.link == "lost":
            jammed = p.p > JAMMED_P
            return [f"t={p.t:.1f}s vehicle {p.sysid} {'JAMMED' if jammed else 'LOST'} (P={p.p:.2f}, link lost)"]
        return [f"t={p.t:.1f}s vehicle {p.sysid} degraded (P={p.p:.2f}, loss {p.link_loss:.0%})"]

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


def _age(age_s: float) -> str:
    return f"{age_s:4.1f}s" if age_s < 100 else f"{min(age_s, 9999.0):4.0f}s"


def _vehicle_line(p: Telemetry, alive: bool, age_s: float) -> str:
    state = "LOST" if p.link == "lost" else ("live" if alive else "gone")
    return (
        f"{p.sysid:>5} {state:<4} {p.link:<8} {p.mode[:7]:<7} {p.x:>7.1f} {p.y:>7.1f} "
        f"{p.p:>4.2f} {p.link_loss:>4.0%} {_bar(p.mission_progress)} {p.mission_seq:>2}/{p.mission_count:<2} {_age(age_s)}"
    )


COLUMNS = (f"{'sysid':>5} {'':<4} {'link':<8} {'mode':<7} {'x(m)':>7} {'y(m)':>7} {'P':>4} {'loss':>4} "
           f"{'progress':<10} {'item':<5} heard")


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


def _header(state: WatchState) -> list[str]:
    s = state.status
    head = f"antijam watch  swarm {state.swarm!r}  GCS {'up' if state.gcs_alive else 'DOWN'}"
    if s is None:
        return [head, "waiting for the GCS's status"]
    head += f"  t={s.t:.1f}s  tick {s.tick} ({s.tick_ms:.1f} ms)"
    target = "target ?" if s.target is None else f"target ({s.target[0]:.0f}, {s.target[1]:.0f}) m"
    up = s.uploads
    line2 = (f"{'HOLD' if s.held else 'flying'}  {target}  reached {len(s.reached)}/{s.vehicles}  "
             f"lost {len(s.lost)}  uploads {up.get('done', 0)} failed {up.get('failed', 0)}")
    return [head, line2]


def render(state: WatchState, now: float, cols: int = 80, rows: int = 24) -> str:
    """The whole view as text at watcher time ``now`` (s), at most ``rows - 1`` lines of
    fewer than ``cols`` characters (the last row is the cursor's: a full screen would scroll
    the header away); vehicles beyond the space are counted, the newest alerts kept."""
    vehicles = sorted(set(state.telemetry) | state.alive)
    rows_v: list[str] = []
    for sysid in vehicles:
        p = state.telemetry.get(sysid)
        rows_v.append(f"{sysid:>5} live  (no telemetry yet)" if p is None
                      else _vehicle_line(p, sysid in state.alive, now - state.heard_at.get(sysid, now)))
    if not vehicles:
        rows_v.append("  (no vehicles yet)")
    tail = [""] + _estimate_lines(state.estimate) + ["", "alerts:"]
    top = _header(state) + ["", COLUMNS]
    budget = max(rows - 1, 1)
    room_v = max(budget - len(top) - len(tail) - 1, 1)  # at least one alert line
    if len(rows_v) > room_v:
        more = len(rows_v) - (room_v - 1)
        rows_v = rows_v[:room_v - 1] + [f"  ... and {more} more vehicle(s)"]
    room_a = max(budget - len(top) - len(rows_v) - len(tail), 0)
    alerts = [f"  {a}" for a in state.alerts] or ["  none"]
    lines = (top + rows_v + tail + (alerts[-room_a:] if room_a else []))[:budget]
    return "\n".join(line[:cols - 1] for line in lines)
