"""Danger zones from the tracker's estimates, made robust to what the estimates get wrong.

Pure numpy, local frame (x east, y north, metres), no clock: ``ZoneKeeper.update`` takes
one tick's estimate and the vehicles' positions and measured P, and returns the discs the
planner keeps out of. What the raw estimate does not give:

1. *Memory.* Each jammer is a track: estimates are matched to tracks by nearest centre
   (a new track only when the tracker reports more jammers than there are tracks), and
   a track's zone is the median of its last ``history`` estimates (centre, r_tau and
   std). One wild tick (early fits jump by 50-150 m) cannot move a zone, and the spread
   of the recent centres (their median distance from the median centre, "jitter") is
   uncertainty too. A track that goes unmatched for ``forget_ticks`` informative ticks
   is dropped (the tracker merged two jammers); while the estimate is uninformative
   every track is kept (jammers do not vanish).
2. *Distance.* An estimate far from every vehicle is fitted from small P and its stated
   std is optimistic; the std used is at least ``far_share`` of how much further than
   two danger radii the nearest vehicle is from the centre.
3. *Near and far.* The uncertainty term is ``sigma_k * std`` once a vehicle is within
   ``near_m`` of the zone's core, ``far_sigma_share`` of it beyond ``far_m`` (linear between;
   1 here, the whole multiple everywhere; the controller's default is 0,
   ``ControlParams.far_sigma_share``): an early, far estimate's std shrinks before the swarm
   gets there (as the swarm's distance to the jammer to the power 1.5 in the sweeps' flights),
   so it need not set the detour (the tightening and the urgent re-plan follow the zone as it
   changes, and the clip of 4 keeps a zone that grows back near the swarm off the vehicles
   that measure themselves safe: without it, that growth sent a sweep flight in loops).
4. *The measured P bounds the zone.* ``radius = r_tau + margin_m + min(sigma_k * std,
   max_extra_m)``; a vehicle whose measured P (plus two binomial standard errors of its
   window) is below ``safe_share * P_tau`` is demonstrably outside the danger disc, so
   the zone is clipped to leave it just outside (never below ``r_tau + floor_m``, except
   where P is the jammer's own and that floor would take the vehicle in: then the estimate's
   ``r_tau`` is what the measurement refutes, as in sweep seed 1, scenario 1004, where the
   merged radius read 74-181 m for a 40 m jammer while vehicles 60-85 m off measured 25 %, and
   the swarm was sent radially out of a zone of 120-180 m): a safe vehicle is never "inside",
   and the planner never has to find it a way out.
   That proof holds where P is the jammer's own (``JAM_P``: the paper's smooth law). Where
   P is the link's loss (no ``JAM_P``: ``Estimate.sensing`` "radio" or "loss-only") it does
   not: a real link's loss is a cliff, under 1 % until a few metres from 50 %, so a clip
   there keeps ``cliff_keep_share`` of the uncertainty term (sinr sweep, seed 1: clipped to
   ``r_tau + floor_m`` round a radio zone 9 m off, a vehicle was jammed 2 m inside the
   true contour), and such a vehicle may be left inside (the planner's way out takes it
   out, as it does one inside a cliff point's growth, 6).
   Where P is the jammer's own, the clip leaves the safe vehicles the planner's
   pad (``clip_pad_m``) too, where the zone would reach past them by more than twice the pad
   (by as much as that excess over one pad, up to a whole pad): a zone known only to stop
   short of the swarm was clipped to 1 m short of the nearest vehicle each tick, the pad
   kept beyond it sent that vehicle 5 m further out, the next clip followed it, and the
   swarm spiralled away from a zone whose size it did not know (closed loop, sweep seed 2,
   scenario 2012: from 86 to 126 m off a 36 m jammer in 8 s). A zone that reaches only a
   little past a vehicle is mostly the estimate itself, not its uncertainty: with the whole
   pad taken off such a zone round a weak jammer placed 13 m off, a tightened path passed
   1.8 m outside its disc, where the other jammer's loss jammed the vehicle (sweep seed 2,
   scenario 2007).
5. *Jammers add up.* The vehicles' loss is the jammers' combined ``1 - prod (1 - P_j)``, so
   beside a second jammer the loss passes ``P_tau`` outside the first one's own disc (sweep
   seed 2: vehicles jammed 1-3 m outside the nearer disc, at a combined P of 0.501 where
   that jammer alone gave 0.45-0.48). Each zone's ``r_tau`` is the radius at which its
   jammer's P, combined with what the other tracks' jammers give at the point of its edge
   nearest to each of them (the paper's law with ``k = 1``: ``P = P_tau ** (d / r_tau)``),
   reaches ``P_tau``, grown by a quarter of ``r_tau`` at most (``combined_r_tau``).
6. *Where a radio measured the cliff is inside.* Without ``JAM_P`` a vehicle's radio measures how
   close its link is to failing (``Estimate.cliff_xy``: where its SINR came within a few dB of the
   failure point, ``models.estimator.interference``). A fitted zone is a circle and a real contour
   is not (shadowing stretched one to 74 m on one side of a 21 m jammer, and vehicles flew into
   it outside the zone): each such point within ``cliff_reach_m`` of a zone's edge puts it inside
   that zone (the nearest edge), ``margin_m`` deep, so the planner takes
   the vehicle out and keeps the others off; a point farther from every zone grows none (the
   caution's radio evidence answers it). The points stay as long as the readings (jammers stand
   still); they are dropped once the vehicles report JAM_P.
7. *Room to turn where a zone moves.* The reaction distance (how far a vehicle flies on its
   old mission before a new one takes effect) is room for a zone that grows or moves
   between a plan and its upload: a path planned round a zone that stays put stays safe.
   So a zone grows by the reaction distance, or by how far its footprint (centre and
   radius) reached beyond its footprints of the last ``history + 1`` ticks if that is less;
   a track younger than that (a jammer just found, maybe from close by) gets all of it.
   Closed loop, seed 1, 20 flights: pooled path ratio 1.152 -> 1.136 (docs/PATHS.md, fifth pass).
"""
from __future__ import annotations

import math
from collections import deque
from dataclasses import dataclass, field

import numpy as np
from numpy.typing import NDArray

from gcs.control.planner import Zone
from models.estimator.snapshot import Estimate

Array = NDArray[np.float64]


@dataclass(frozen=True)
class ZoneParams:
    """How estimates become zones (metres unless stated)."""

    margin_m: float = 4.0  # fixed margin beyond the estimated r_tau
    sigma_k: float = 2.0  # extra margin per metre of std
    # cap of the uncertainty term (20 flew 5 % shorter in the closed-loop study of
    # docs/PATHS.md, but it was not shown safe on the real sweep: kept at 40)
    max_extra_m: float = 40.0
    # share of the reaction distance (``extra_m``) a zone grows by. 1: all of it. At 0 the
    # closed-loop study flew 5 % shorter, but a real sweep on a loaded machine flew five
    # vehicles into a weak jammer the tracker placed from 20 m (docs/PATHS.md)
    reaction_share: float = 1.0
    # the uncertainty multiple of a zone far from every vehicle, as a share of ``sigma_k``: its
    # uncertainty shrinks before the swarm gets there (and the zone is re-planned if it grows),
    # so a wide early zone does not set a wide detour; the whole ``sigma_k`` applies once a vehicle
    # is within ``near_m`` of the zone's core (r_tau + margin_m), sliding between ``near_m`` and ``far_m``
    far_sigma_share: float = 1.0
    # a zone grows by the reaction distance only as far as it grew itself lately (module doc, 6):
    # False, the whole reaction distance for every zone, always
    reaction_by_growth: bool = True
    near_m: float = 20.0
    far_m: float = 60.0
    max_std_m: float = 60.0  # estimates less certain than this make no zone
    far_share: float = 0.1  # std floor as a share of the distance to the nearest vehicle
    floor_m: float = 2.0  # clipping never shrinks a zone below r_tau + this
    safe_share: float = 0.8  # P below this share of P_tau (upper bound) proves a vehicle safe
    clip_gap_m: float = 1.0  # a safe vehicle is left this far outside a clipped zone
    # ... and this much more where P is the jammer's own (JAM_P; module doc, 4): the planner's pad
    # (``ControlParams.plan_pad_m``, which the controller passes), so that the pad kept beyond a
    # clipped edge does not push a proven-safe vehicle out by itself each tick
    clip_pad_m: float = 0.0
    cliff_keep_share: float = 0.5  # ... and a clip keeps this share of the uncertainty term where P is link loss
    history: int = 5  # estimates per track in the median
    cliff_reach_m: float = 40.0  # a cliff point this far outside a zone's edge or nearer grows it (module doc, 6)
    forget_ticks: int = 20  # unmatched informative ticks before a track is dropped


@dataclass
class _Track:
    entries: deque[tuple[float, float, float, float]] = field(default_factory=lambda: deque(maxlen=5))
    missed: int = 0
    nearest_m: float = math.inf  # the closest any vehicle has been to its centre (m)
    # the zone's footprint (centre x, y, radius before the reaction distance) at its last ticks
    footprints: deque[tuple[float, float, float]] = field(default_factory=lambda: deque(maxlen=6))

    def growth_m(self, x: float, y: float, radius: float) -> float:
        """How far the footprint ``(x, y, radius)`` reaches beyond the ones of the last ticks,
        at most (inf for a track too young to tell)."""
        if len(self.footprints) < self.footprints.maxlen:  # type: ignore[operator]
            return math.inf
        return max(0.0, max(radius - r + math.hypot(x - fx, y - fy) for fx, fy, r in self.footprints))

    def centre(self) -> Array:
        e = np.array(self.entries)
        return np.median(e[:, :2], axis=0)


class ZoneKeeper:
    """Tracks jammers across ticks and turns them into zones (see module doc)."""

    def __init__(self, params: ZoneParams = ZoneParams(), p_tau: float = 0.5, window_packets: int | None = None) -> None:
        self.params = params
        self.p_tau = p_tau
        self.window_packets = window_packets
        self.tracks: list[_Track] = []
        self.sensing = ""  # how the vehicles' P was last said to be sensed (``Estimate.sensing``; "": not yet)
        self.cliff = np.zeros((0, 2))  # where radios measured the cliff (module doc, 6)

    @property
    def link_loss(self) -> bool:
        """P is the link's loss, not the jammer's (module doc, 4)."""
        return self.sensing not in ("", "jam-p")

    @property
    def jam_p(self) -> bool:
        """P is known to be the jammer's own: the vehicles report JAM_P."""
        return self.sensing == "jam-p"

    def update(self, est: Estimate | None, positions: Array, p: Array, extra_m: float = 0.0) -> list[Zone]:
        """Zones after this tick's estimate (None or uninformative: the tracks as they are),
        each grown by ``reaction_share`` of ``extra_m`` (the reaction distance) before the clipping."""
        if est is not None and est.sensing:
            self.sensing = est.sensing
        if est is not None and est.cliff_xy is not None:
            self.cliff = np.asarray(est.cliff_xy, dtype=float).reshape(-1, 2)
        elif est is not None and est.sensing == "jam-p":
            self.cliff = np.zeros((0, 2))  # the vehicles measure P themselves now
        if est is not None and est.informative:
            good = [j for j in est.jammers if j.pos_std_m <= self.params.max_std_m and math.isfinite(j.r_tau_m)]
            self._match([(j.x, j.y, max(j.r_tau_m, 0.0), j.zone_std_m) for j in good])
        return self.zones(positions, p, extra_m)

    def _match(self, entries: list[tuple[float, float, float, float]]) -> None:
        """Each estimate joins its nearest track (pairs taken nearest first); an estimate
        left over (the tracker reports more jammers than there are tracks) starts one."""
        pairs = sorted((math.dist(t.centre(), e[:2]), k, i) for k, t in enumerate(self.tracks) for i, e in enumerate(entries))
        used_t: set[int] = set()
        used_e: set[int] = set()
        for _, k, i in pairs:
            if k not in used_t and i not in used_e:
                self.tracks[k].entries.append(entries[i])
                used_t.add(k)
                used_e.add(i)
        for i, e in enumerate(entries):
            if i not in used_e:
                t = _Track(deque(maxlen=self.params.history), footprints=deque(maxlen=self.params.history + 1))
                t.entries.append(e)
                self.tracks.append(t)
                used_t.add(len(self.tracks) - 1)
        for k, t in enumerate(self.tracks):
            t.missed = 0 if k in used_t else t.missed + 1
        if entries:
            self.tracks = [t for t in self.tracks if t.missed < self.params.forget_ticks]

    def zones(self, positions: Array, p: Array, extra_m: float = 0.0) -> list[Zone]:
        """One zone per track, grown by ``extra_m`` and clipped by the vehicles' measured P."""
        pos = np.asarray(positions, dtype=float).reshape(-1, 2)
        pm = np.asarray(p, dtype=float).reshape(-1)
        cores = [(t.centre(), float(np.median(np.array(t.entries)[:, 2]))) for t in self.tracks]
        safe = self._safe(pm)
        out = []
        for k, t in enumerate(self.tracks):
            c, r = cores[k]
            others = [(float(np.linalg.norm(c - ck)), rk) for i, (ck, rk) in enumerate(cores) if i != k]
            out.append(self._zone(t, c, combined_r_tau(r, others, self.p_tau), pos, safe, extra_m))
        return self._cliff_inside(out)

    def _cliff_inside(self, zones: list[Zone]) -> list[Zone]:
        """Each zone grown to hold the cliff points nearest its edge, ``margin_m`` deep (module doc, 6). Not
        the reaction distance too: a point stays put once measured (room to turn is for zones that move,
        7), the vehicle that measured it is in the band ``cliff_db`` short of failing, and with it (sinr
        sweep, seed 1, scenario 1014: 13-34 m at --speed 10) one lobe grew a zone round a 34 m contour to
        144 m."""
        if not zones or not len(self.cliff):
            return zones
        c = np.array([[z.x, z.y] for z in zones])
        r = np.array([z.radius_m for z in zones])
        d = np.linalg.norm(self.cliff[:, None, :] - c[None, :, :], axis=-1)  # (points, zones)
        k = np.argmin(d - r[None, :], axis=1)
        gap = d[np.arange(len(d)), k] - r[k]
        near = np.flatnonzero(gap <= self.params.cliff_reach_m)
        need = r.copy()
        np.maximum.at(need, k[near], d[near, k[near]] + self.params.margin_m)
        return [z if need[i] <= z.radius_m else Zone(z.x, z.y, float(need[i]), z.spread_m) for i, z in enumerate(zones)]

    def _zone(self, t: _Track, c: Array, r_tau: float, pos: Array, safe: NDArray[np.bool_], extra_m: float) -> Zone:
        """Track ``t``'s zone round its centre ``c`` with its core ``r_tau`` (``zones``);
        ``safe``: the vehicles whose measured P proves them outside every disc."""
        q = self.params
        e = np.array(t.entries)
        jitter = float(np.median(np.linalg.norm(e[:, :2] - c, axis=1)))
        dist = np.linalg.norm(pos - c, axis=1) if len(pos) else np.array([0.0])
        t.nearest_m = min(t.nearest_m, float(dist.min())) if len(pos) else t.nearest_m
        # fitted from P measured near by: a swarm flying away does not make it less certain
        far = q.far_share * max(min(t.nearest_m, float(dist.min())) - 2.0 * r_tau, 0.0)
        std = math.hypot(float(np.median(e[:, 3])), jitter, far)
        core_gap = float(dist.min()) - r_tau - q.margin_m if len(pos) else math.inf
        near = min(max((q.far_m - core_gap) / max(q.far_m - q.near_m, 1e-9), 0.0), 1.0)
        spread = min(q.sigma_k * (q.far_sigma_share + (1.0 - q.far_sigma_share) * near) * std, q.max_extra_m)
        radius = r_tau + q.margin_m + spread
        grew = t.growth_m(float(c[0]), float(c[1]), radius) if q.reaction_by_growth else math.inf
        t.footprints.append((float(c[0]), float(c[1]), radius))
        radius += q.reaction_share * min(max(extra_m, 0.0), grew)
        if len(pos) and np.any(safe):
            outside = float(dist[safe].min()) - q.clip_gap_m  # just outside the nearest safe vehicle
            tight = outside
            keep = q.cliff_keep_share * spread if self.link_loss else 0.0
            floor = r_tau + q.floor_m + keep
            if self.jam_p:  # module doc, 4
                # the pad too, as far as the zone would reach past the vehicle beyond a pad; and the vehicle's
                # own P outranks an r_tau that puts it inside the disc
                tight -= min(q.clip_pad_m, max(radius - outside - q.clip_pad_m, 0.0))
                floor = min(floor, outside)
            radius = min(radius, max(tight, floor))
        spread = max(0.0, min(spread, radius - r_tau - q.floor_m))
        return Zone(float(c[0]), float(c[1]), float(radius), float(spread))

    def _safe(self, pm: Array) -> NDArray[np.bool_]:
        """Vehicles whose measured P proves them outside the danger disc."""
        w = float(self.window_packets or 100)
        p = np.clip(np.nan_to_num(pm, nan=1.0), 0.0, 1.0)
        upper = p + 2.0 * np.sqrt(p * (1.0 - p) / w) + 1.0 / w
        return upper < self.params.safe_share * self.p_tau


def combined_r_tau(r_tau: float, others: list[tuple[float, float]], p_tau: float, cap_share: float = 0.25) -> float:
    """The radius at which one jammer's P (danger radius ``r_tau``), combined with the P of
    the ``others`` (each: distance between the centres, its danger radius) at the point of
    this disc's edge nearest to each, reaches ``p_tau`` (module doc, 5). The paper's law with
    ``k = 1``: a jammer of radius ``r`` gives ``p_tau ** (d / r)`` at ``d``, a long tail (a
    third of P_tau at two radii), so an estimate too strong far away would swell every zone
    near it: the growth is at most ``cap_share`` of ``r_tau`` (sweep seed 2 with no cap: a
    phantom of r_tau ~ 100 m 124 m away grew a 23 m jammer's zone to 126 m, and the swarm
    was told to hold all over the map). A fixed point from ``r_tau``: each step widens it."""
    top = r_tau * (1.0 + max(cap_share, 0.0))
    if r_tau <= 0.0 or not others or not 0.0 < p_tau < 1.0:
        return r_tau
    r = r_tau
    for _ in range(20):
        keep = 1.0
        for d, rk in others:
            if rk > 0.0 and math.isfinite(rk):
                keep *= 1.0 - p_tau ** (max(d - r, 0.0) / rk)
        if keep <= 1.0 - p_tau:  # the others alone jam at the edge
            return top
        new = min(r_tau * math.log(1.0 - (1.0 - p_tau) / keep) / math.log(p_tau), top)
        if new - r < 1e-3:
            return max(new, r)
        r = new
    return r
