"""React before the cliff: slow the swarm while loss rises and no estimate can be planned around.

Pure, no clock (``now_s`` is vehicle time). A real jammer's loss stays near zero until a
vehicle is close, then climbs from 1 % to 50 % within about 20 m (issue 19), and with no
``JAM_P`` the only evidence is the link's own loss (``gcs.fleet.loss``). So the first rise
counts: ``Caution.update`` runs every tick and

- calls a vehicle's loss **rising** when its recent window is above both the window
  before it and its far-field baseline by ``z`` binomial standard errors, and at least
  ``min_rise_p`` (one lost frame, or a steady far-field 1-3 %, is not a rise), for
  ``confirm_ticks`` ticks in a row;
- calls an estimate **confident** when it is informative and a jammer is placed (``placed_std_m``:
  ``hypot(pos_std, r_tau_std)``, as ``gcs.control.zones`` uses it, less a radio zone's share from
  the link's failure point, which shrinks only from loss at the cliff and which the zone's own
  uncertainty term keeps) to ``max_zone_std_m``: 20 m, where the zone's uncertainty term (2 std,
  capped at 40 m) stops covering it (a tracked zone whose uncertainty term is under 40 m counts
  alike); a vehicle's
  loss is **explained** when a confident jammer or zone lies within its ``r_tau + explain_m``
  and the loss no longer rises (a loss still rising beside a zone says the zone is wrong);
- while some vehicle's loss rises unexplained, slows the swarm (``SpeedOrder``: the station's
  speed keeper sends DO_CHANGE_SPEED) to the **caution speed**, the speed at which loss can
  grow by at most ``growth_per_cycle`` in one control-and-upload cycle on the steepest loss
  curve designed for (a logistic of width ``steepest_width_m``, whose slope peaks at
  ``1 / (4 w)`` per metre): ``v = growth_per_cycle * 4 w / cycle_s``, between
  ``min_speed_mps`` and the planned cruise; ``cycle_s`` is the tick period, the measured
  upload time and the loss window's lag (the service measures them);
- ends every caution, with its reason: a confident estimate explains every vehicle with loss; the loss fell back below ``min_rise_p`` on every vehicle; or
  ``max_s`` passed (a phantom from far-field loss never stops the swarm for good; then no
  new caution for ``cooldown_s``).

Radio evidence (``models.estimator.interference``, through ``Estimate.sinr_margin_db``): a
vehicle whose radio measures its SINR within ``sinr_margin_db`` of the SINR at which its link
fails is near a jammer before it loses any frame (a noise *rise* over time was tried: it
vanishes once the swarm slows, and the caution flapped). While no estimate is confident it
begins and holds a caution as a rising loss does, ended by a jammer placed to
``radio_confident_m`` (``placed_std_m``; that jammer's estimate then answers the radio evidence
while it stays placed to ``radio_confident_hold_m``, so a stated std jittering about the
threshold does not slow and free the swarm every few seconds; meanwhile it answers for the
whole swarm, and cliff points, ``gcs.control.zones``, keep vehicles off what its zone misses), the SINR margin recovering, or ``radio_max_s`` (not while a
radio is within ``cliff_guard_db`` of failing: that is its own link, no phantom; such a radio is
answered only by a placed jammer near it, ``_answers``, and no cooldown keeps it from beginning a
caution; a loss caution that times out with radio evidence unanswered goes on as a radio one). Each
vehicle's speed follows its own radio's margin ``m`` now, down and up (slowing to the worst margin
seen held swarms at 1.1 m/s long after they had passed the closest point; the whole swarm at the
speed of the one nearest the cliff held the others, 10-20 m further out, as slow): a failure point
at least ``c`` from its jammer (``closest_fail_m``, or the radio estimate's nearest failure contour
in any draw of its posterior where that is further, ``closest_fail``), on a path-loss exponent of
at most ``steepest_exp``, is at least ``c (10 ** (m / (10 steepest_exp)) - 1)`` further in, and the
vehicle covers that in no less than one cycle and its reading's age (at most ``radio_mps``; at least
the caution speed where a zone is planned round near it and its margin is ``cliff_crawl_db`` or more, else
``crawl_mps``: with no zone to steer it off the cliff, a vehicle at its failure point has no room, and within
3 dB of it a plan round a zone comes a cycle too late) (a radio-held caution is not a far-field
phantom: the noise is measured, so it gets longer than ``max_s``). A loss rising under it slows the
whole swarm to one speed again.

Blind cruise: with nothing but link loss to go on (``Estimate.sensing == "loss-only"``: no
``JAM_P``, no RADIO_STATUS) the loss curve's cliff is seen only once loss has begun, so the
swarm's cruise is at most ``blind_mps`` for the whole flight (an alert says so once); a caution
ends back at that cruise, not the planned one.

Why slow and not hold: a held swarm (LOITER) stops sampling the loss field and takes no
missions (``gcs.fleet.modes``), so an estimate it waits for may never come; a slow one keeps
measuring, keeps its missions and is re-planned as soon as zones appear.
"""
from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np

from gcs.control.decision import LossTrend, SpeedOrder, VehicleView
from models.estimator.snapshot import Estimate, JammerEstimate

MATCH_M = 2.0  # a vehicle's own radio margin is the one reported this close to where it is (m)
STALE_S = 3.0  # ... and one older than this (vehicle s) counts no higher than the swarm's least


@dataclass(frozen=True)
class CautionParams:
    z: float = 2.5  # standard errors a window must rise by
    min_rise_p: float = 0.05  # ... and at least this loss share
    confirm_ticks: int = 1  # ticks in a row a rise must last (one: the curve leaves no time for two)
    max_zone_std_m: float = 20.0  # an estimate less certain than this is too uncertain to plan around (m)
    explain_m: float = 40.0  # a confident jammer explains the loss of a vehicle within r_tau + this (m)
    max_s: float = 30.0  # a caution ends after this at the latest (vehicle s)
    cooldown_s: float = 10.0  # ... and none begins for this long after one that timed out (vehicle s)
    steepest_width_m: float = 3.3  # logistic width of the steepest loss curve designed for: 1 % -> 50 % in 15 m
    growth_per_cycle: float = 0.25  # loss may grow by at most this in one control-and-upload cycle
    min_speed_mps: float = 1.0
    sinr_margin_db: float = 15.0  # a vehicle's measured SINR this close to its failure SINR is evidence of a jammer (dB):
    # 8 dB was 15-20 m before the cliff (the ratio falls 0.5 dB/m there), crossed within one tick at 5 m/s
    sinr_hysteresis_db: float = 3.0
    radio_mps: float = 5.0  # the fastest a caution on radio evidence alone flies (m/s; the room per cycle sets it
    # below this): 2.5 held swarms at half the planned cruise while 100 m and more from the jammer, where the
    # margin's room allowed 4-5 m/s; five sinr flights (seed 1: 1004, 1010, 1013, 1014, 1017) 2 -> 4 reached
    # the target in time, none jammed (docs/WORLDS.md, session 9)
    closest_fail_m: float = 10.0  # the nearest a link's failure point may lie to its jammer (m: the 15-35 m
    # contours flown, bent in to 11 m by shadowing) ...
    steepest_exp: float = 4.0  # ... and the steepest path-loss exponent there (the interference fit's largest)
    radio_max_s: float = 120.0  # a caution held by radio evidence ends after this at the latest (vehicle s) ...
    cliff_guard_db: float = 1.0  # ... unless a vehicle's radio is this near failing (dB), which no cooldown keeps
    # from beginning one either: its own link, no phantom (a time-out sent four vehicles at the cliff on at the
    # cruise, and one was jammed 2 s later: paper sweep, seed 2, 2017)
    radio_confident_m: float = 20.0  # a radio caution ends on a jammer placed this well (placed_std_m, m; it was 12 m
    # of zone std, with the failure point's share, which held flights 120 s with the jammer 5 m off; before the
    # radio fit's std was honest, fits claiming 18-20 m ended it and the swarm sped into zones that were wider)
    radio_confident_hold_m: float = 26.0  # ... and that jammer's estimate answers the radio evidence while it
    # stays placed this well (a fit's stated std jitters by several metres tick to tick: ending at the threshold
    # and beginning again a metre over it slowed the swarm to the caution speed every few seconds)
    cliff_crawl_db: float = 3.0  # a radio this near its failure point crawls (``crawl_mps``), zone or none: the cliff
    # points' band (``models.estimator.interference`` cliff_db), inside the zone by measurement
    blind_mps: float = 2.5  # the cruise while only link loss can tell where danger is (m/s)
    crawl_mps: float = 0.3  # with no zone to plan round, a radio caution's speed is the room per cycle down to this
    # (m/s), not down to the caution speed: that floor (1.2-1.3 m/s) is more than the room below 4-5 dB, and flew a
    # vehicle measured at its failure point 4.5 m further in, into the jammer, before the first zone came (sinr
    # sweep seed 1, 1013); crawling, the others go on measuring and a zone comes first


def rising(t: LossTrend, q: CautionParams) -> bool:
    """Is this loss rising: the recent window above the one before and the baseline by ``q.z``
    standard errors, and at least ``q.min_rise_p``?"""
    n = t.recent[1]
    if n <= 0:
        return False
    p = LossTrend.share(t.recent)
    if p < q.min_rise_p:
        return False
    for ref in (t.before, t.base):
        if ref[1] <= 0:
            continue
        p0 = max((t.recent[0] + ref[0]) / (n + ref[1]), 1.0 / (n + ref[1]))
        se = math.sqrt(p0 * (1.0 - p0) * (1.0 / n + 1.0 / ref[1]))
        if p - LossTrend.share(ref) < q.z * se:
            return False
    return True


class Caution:
    """The swarm's caution state across ticks (module doc)."""

    def __init__(self, params: CautionParams = CautionParams()) -> None:
        self.params = params
        self.active = False
        self.since = 0.0
        self.speed_mps: float | None = None  # the caution speed told, while active (each vehicle's least)
        self.each: dict[int, float] | None = None  # sysid -> its own speed, while a radio caution sets them
        self.cooldown_until = -math.inf
        self.streak: dict[int, int] = {}
        self.count = 0  # cautions begun
        self.blind = False  # flying at the blind cruise (module doc)
        self.by_radio = False  # the caution began on radio evidence
        self.answered: tuple[float, float] | None = None  # the jammer whose confident estimate ended a radio caution
        self.guarded = False  # this caution's time-out is held off by a radio at its cliff (``cliff_guard_db``), said

    def caution_speed(self, planned_mps: float, cycle_s: float) -> float:
        """The speed at which loss grows by at most ``growth_per_cycle`` in one cycle (m/s)."""
        q = self.params
        step_m = q.growth_per_cycle * 4.0 * q.steepest_width_m
        return min(max(step_m / max(cycle_s, 1e-3), q.min_speed_mps), planned_mps)

    def _room(self, margin_db: float, closest_m: float | None = None) -> float:
        """How far (m) a vehicle whose radio is ``margin_db`` above its failure point is from that point at
        least: jammer-dominated log-distance, the ratio rises ``10 n log10`` of the distance to the jammer,
        so the point lies ``closest (10 ** (margin / (10 steepest_exp)) - 1)`` or more further in, the
        failure point ``closest`` (``closest_m``, at least ``closest_fail_m``) or more from its jammer."""
        q = self.params
        closest = max(q.closest_fail_m, closest_m or 0.0)
        return closest * (10.0 ** (max(margin_db, 0.0) / (10.0 * q.steepest_exp)) - 1.0)

    @staticmethod
    def closest_fail(est: Estimate | None) -> float | None:
        """The nearest a radio's failure point may lie to its jammer by the radio estimate (m): the least,
        over its shown jammers, of the nearest point of their failure contours in any draw of their posterior
        (``JammerEstimate.fail_near_m``); None where there is none (``closest_fail_m`` then)."""
        if est is None or not est.informative or est.sensing != "radio":
            return None
        near = [j.fail_near_m for j in est.jammers if j.fail_near_m is not None and math.isfinite(j.fail_near_m)]
        return min(near) if near else None

    def radio_speed(self, margin_db: float, planned_mps: float, cycle_s: float, closest_m: float | None = None,
                    zoned: bool = True) -> float:
        """A radio caution's speed: the failure point not reached within one cycle (``_room``), at most
        ``radio_mps`` and the planned cruise (m/s, one decimal); at least the caution speed where ``zoned``
        (a zone is planned round: the planner steers vehicles off it and off the cliff points it holds)
        and the margin is ``cliff_crawl_db`` or more, else ``crawl_mps`` (nothing steers a radio at its failure
        point off the cliff, and it has no room; within ``cliff_crawl_db`` of it a zone near it is not enough
        either: vehicles 0-1.5 dB from failing flew on at the caution speed's 1.0-1.2 m/s, 3 m a cycle, with
        the contour 1.7-3 m away, and two were jammed before the plan round the zone took them off it; sinr
        sweep, seed 1, 1013)."""
        q = self.params
        floor = self.caution_speed(planned_mps, cycle_s) if zoned and margin_db >= q.cliff_crawl_db else q.crawl_mps
        v = max(self._room(margin_db, closest_m) / max(cycle_s, 1e-3), floor)
        return round(min(v, q.radio_mps, planned_mps), 1)

    def radio_speeds(self, est: Estimate, vehicles: list[VehicleView], planned_mps: float, cycle_s: float,
                     zones: Sequence[Any]) -> dict[int, float]:
        """Each vehicle's radio-caution speed from its own margin (``Estimate.sinr_margins_xy``, matched by
        position within ``MATCH_M``). A vehicle's margin bounds its own distance to the failure point, not
        another's: one at the cliff held the whole swarm to 1.1-1.3 m/s while the others, 10-20 m further
        out, had the room for 2-4 m/s. The room is flown in the cycle and the reading's age together (it
        flew on since); a vehicle with no reading of its own, or one older than ``STALE_S`` (its link may be
        failing), gets the least of its own and the swarm's margin. Each is ``zoned`` (the caution speed's
        floor, else the crawl) by a zone whose edge lies within ``explain_m`` of it, not by one anywhere."""
        closest = self.closest_fail(est)
        own = est.sinr_margins_xy if est.sinr_margins_xy is not None else np.zeros((0, 4))
        out: dict[int, float] = {}
        if not vehicles:  # none to give its own: the swarm's, from the least margin
            return {-1: self.radio_speed(est.sinr_margin_db, planned_mps, cycle_s, closest, bool(zones))}
        for v in vehicles:
            m, age = est.sinr_margin_db, 0.0
            if len(own):
                d = np.hypot(own[:, 0] - v.x, own[:, 1] - v.y)
                k = int(np.argmin(d))
                if d[k] <= MATCH_M:
                    m, age = float(own[k, 2]), float(own[k, 3])
                    if age > STALE_S:
                        m = min(m, est.sinr_margin_db)
            near = any(math.hypot(v.x - z.x, v.y - z.y) - z.radius_m <= self.params.explain_m for z in zones)
            out[v.sysid] = self.radio_speed(m, planned_mps, cycle_s + age, closest, near)
        return out

    def _take(self, each: dict[int, float]) -> dict[int, float] | None:
        """Hold ``each`` (sysid -> m/s, not empty; ``radio_speeds``) as the speeds told; the order's
        ``per_vehicle`` (None where it is the swarm's one speed)."""
        self.each = {k: v for k, v in each.items() if k >= 0} or None
        self.speed_mps = min(each.values())
        return dict(self.each) if self.each else None

    def _radio_order(self, each: dict[int, float], how: str, est: Estimate, zones: Sequence[Any], cycle_s: float) -> SpeedOrder:
        """A radio caution's order: each vehicle of ``each`` (sysid -> m/s, not empty) its own speed."""
        per_vehicle = self._take(each)
        return SpeedOrder(self.speed_mps, f"caution: a radio's SINR {est.sinr_margin_db:.1f} dB above its failure point under a "
                                          f"radio caution: vehicles {how} to {_span(each)} (a failure point at least "
                                          f"{self._room(est.sinr_margin_db, self.closest_fail(est)):.1f} m further, one "
                                          f"{cycle_s:.1f} s cycle{'' if zones else ', no zone to plan round'})", per_vehicle)

    def confident(self, est: Estimate | None) -> list[JammerEstimate]:
        """The jammers of ``est`` certain enough to plan around."""
        if est is None or not est.informative:
            return []
        return [j for j in est.jammers if math.isfinite(j.r_tau_m) and j.placed_std_m <= self.params.max_zone_std_m]

    def placed(self, est: Estimate | None) -> list[JammerEstimate]:
        """The jammers of ``est`` that answer radio evidence: placed to ``radio_confident_m`` (their
        ``placed_std_m``: the link's failure point, learned only from loss at the cliff, does not
        shrink while the swarm stands off, and the zone's uncertainty term already holds it), or the
        one that ended the last radio caution, still placed to ``radio_confident_hold_m``."""
        if est is None or not est.informative:
            return []
        return [j for j in est.jammers if math.isfinite(j.r_tau_m)
                and (j.placed_std_m <= self.params.radio_confident_m or self._still_answers(j))]

    def _answers(self, est: Estimate, conf: list[JammerEstimate]) -> bool:
        """The placed jammers ``conf`` account for the radio evidence: each vehicle whose own fresh reading
        (``STALE_S``) is within ``cliff_guard_db`` of failing lies within ``2 r_tau + explain_m`` of one; a radio
        further from failing is answered by any placed jammer (one jammer is heard 100 m and more away, and a
        paper world's gradual loss teaches a failure point 2-3 dB high: within 3 dB of it, or 6, held single-jammer
        flights to the limit). A jammer placed on one side of the swarm does not answer a radio failing on the
        other: the first of two jammers' estimate ended the caution while a vehicle's radio stood 1.7 dB under
        its failure point 110 m from it, near the second, and four vehicles sped into that one (paper sweep,
        seed 2, 2017)."""
        if not conf:
            return False
        m = est.sinr_margins_xy
        if m is None or not len(m):
            return True
        low = m[(m[:, 2] < self.params.cliff_guard_db) & (m[:, 3] <= STALE_S)]
        return all(any(math.dist((float(x), float(y)), (j.x, j.y)) <= 2.0 * j.r_tau_m + self.params.explain_m
                       for j in conf) for x, y in low[:, :2])

    def _explained(self, v: VehicleView, sure: list[tuple[float, float, float]]) -> bool:
        """Its loss is accounted for: a confident zone lies near it, and its loss no longer rises
        (a vehicle planned round a right zone sees its loss level off; one whose loss still rises
        beside a zone is evidence the zone is wrong: sinr worlds gave 5 m zones for 25 m jammers)."""
        if self.streak.get(v.sysid, 0) > 0:
            return False
        return any(math.dist((v.x, v.y), (x, y)) <= r + self.params.explain_m for x, y, r in sure)

    def update(self, now_s: float, vehicles: list[VehicleView], est: Estimate | None, planned_mps: float,
               cycle_s: float, zones: Sequence[Any] = ()) -> SpeedOrder | None:
        """This tick's change of cruise (None: no change). ``zones``: the controller's tracked
        zones (``gcs.control.zones``); one whose uncertainty term is under ``2 max_zone_std_m``
        (not capped) explains a vehicle's loss as a confident jammer of this tick does."""
        q = self.params
        if not self.blind and est is not None and est.sensing == "loss-only" and planned_mps > q.blind_mps:
            self.blind = True
            if not self.active:
                return SpeedOrder(q.blind_mps, (
                    f"blind cruise: no vehicle reports JAM_P or RADIO_STATUS, so only link loss can tell where a "
                    f"jammer is, and a loss curve's cliff shows only once loss has begun: swarm flies at most "
                    f"{q.blind_mps:.1f} m/s"))
        if self.blind:
            planned_mps = min(planned_mps, q.blind_mps)
        live = [v for v in vehicles if not v.lost and v.loss is not None]
        for v in live:
            self.streak[v.sysid] = self.streak.get(v.sysid, 0) + 1 if rising(v.loss, q) else 0  # type: ignore[arg-type]
        confident = self.confident(est)
        sure = [(j.x, j.y, j.r_tau_m) for j in confident]
        sure += [(z.x, z.y, z.radius_m) for z in zones if z.spread_m < 2.0 * q.max_zone_std_m]
        # radio evidence holds until an estimate itself is confident (a tracked zone's spread is not
        # enough: one 23 m off to the wrong side "explained" the loss and the swarm sped into the jammer)
        conf = self.placed(est)
        if self.answered is not None and not any(self._still_answers(j) for j in conf):
            self.answered = None  # that jammer's estimate loosened past the hold, or moved away
        # ... and once begun, until the margin is ``sinr_hysteresis_db`` wider (readings jitter by a dB or two)
        edge = q.sinr_margin_db + (q.sinr_hysteresis_db if self.active and self.by_radio else 0.0)
        radio = est is not None and est.sensing == "radio" and est.sinr_margin_db < edge and not self._answers(est, conf)
        at_cliff = est is not None and est.sensing == "radio" and est.sinr_margin_db < q.cliff_guard_db
        if not self.active:
            up = [v for v in live if self.streak.get(v.sysid, 0) >= q.confirm_ticks and not self._explained(v, sure)]
            if (not up and not radio) or (now_s < self.cooldown_until and not (radio and at_cliff)):
                return None
            self.active, self.since, self.count, self.guarded = True, now_s, self.count + 1, False
            self.speed_mps = round(self.caution_speed(planned_mps, cycle_s), 1)
            self.by_radio = radio
            if not up:
                each = self.radio_speeds(est, live, planned_mps, cycle_s, zones)  # type: ignore[arg-type]
                per_vehicle = self._take(each)
                return SpeedOrder(self.speed_mps, (
                    f"caution: a vehicle's radio measures its SINR {est.sinr_margin_db:.1f} dB above the SINR its link "  # type: ignore[union-attr]
                    f"fails at (a jammer felt before any frame is lost) and {self._why_unsure(est, True)}: vehicles slowed to "
                    f"{_span(each)}"), per_vehicle)
            worst = max(up, key=lambda v: LossTrend.share(v.loss.recent))  # type: ignore[union-attr]
            return SpeedOrder(self.speed_mps, (
                f"caution: loss rising on vehicle(s) {sorted(v.sysid for v in up)} (vehicle {worst.sysid}: "
                f"{_pct(worst.loss.recent)} now, {_pct(worst.loss.before)} before, {_pct(worst.loss.base)} far field) "  # type: ignore[union-attr]
                f"and {self._why_unsure(est) if not sure else 'still rising beside the zones estimated'}: swarm slowed to {self.speed_mps:.1f} m/s "
                f"(loss can grow by {q.growth_per_cycle:.0%} in one {cycle_s:.1f} s cycle at most)"))
        worrying = [v for v in live if LossTrend.share(v.loss.recent) >= q.min_rise_p  # type: ignore[union-attr]
                    and not self._explained(v, sure)]
        radio_was = self.by_radio
        limit = q.radio_max_s if radio_was else q.max_s
        timed_out = now_s - self.since >= limit
        if timed_out and radio_was and at_cliff:
            if not self.guarded:  # a radio at its cliff is no phantom: the caution holds (said once)
                self.guarded = True
                return SpeedOrder(self.speed_mps, (
                    f"caution held past its {limit:g} s limit: a vehicle's radio measures its SINR "
                    f"{est.sinr_margin_db:.1f} dB above its failure point (under {q.cliff_guard_db:g} dB: its own "  # type: ignore[union-attr]
                    f"link, no phantom); it ends once every radio is further from failing"),
                    dict(self.each) if self.each else None)
        elif timed_out and not radio_was and radio:
            # a loss caution timed out, but a radio's margin is its own: a radio caution from now (the loss one's
            # time-out, then its cooldown, sent vehicles on at the cruise and one flew into the jammer: paper
            # sweep, seed 1, 1017)
            self.by_radio, self.since = True, now_s
            each = self.radio_speeds(est, live, planned_mps, cycle_s, zones)  # type: ignore[arg-type]
            return self._radio_order(each, f"held, past the loss caution's {limit:g} s limit, at", est, zones, cycle_s)  # type: ignore[arg-type]
        elif timed_out:
            self.cooldown_until = now_s + q.cooldown_s
            return self._end(f"caution ended: timed out after {limit:g} s with {self._why_unsure(est, radio_was)}; "
                             f"no new caution for {q.cooldown_s:g} s unless a radio is within {q.cliff_guard_db:g} dB "
                             f"of failing")
        slow = round(self.caution_speed(planned_mps, cycle_s), 1)
        up = [v for v in live if self.streak.get(v.sysid, 0) >= q.confirm_ticks and not self._explained(v, sure)]
        if up and self.each and max(self.each.values()) > slow:
            # each vehicle no faster than the caution speed, and the ones its radio holds slower stay so (all at
            # the slowest one's 0.3 m/s held paper flights to the limit)
            capped = {k: min(v, slow) for k, v in self.each.items()}
            self.each, self.speed_mps = capped, min(capped.values())
            return SpeedOrder(self.speed_mps, f"caution: loss rising on vehicle(s) {sorted(v.sysid for v in up)} under a "
                                              f"radio caution: vehicles slowed further to {_span(capped)}", dict(capped))
        if up and self.speed_mps is not None and self.speed_mps > slow and not self.each:
            self.speed_mps = slow
            return SpeedOrder(slow, f"caution: loss rising on vehicle(s) {sorted(v.sysid for v in up)} under a radio "
                                    f"caution: swarm slowed further to {slow:.1f} m/s")
        if radio and not up and self.speed_mps is not None:  # each radio's margin now sets its speed, down or up
            was = self.each or {}
            new = {}
            for sysid, to in self.radio_speeds(est, live, planned_mps, cycle_s, zones).items():  # type: ignore[arg-type]
                old = was.get(sysid, self.speed_mps)
                # up by a quarter or more, and not while loss worries: no chatter
                new[sysid] = to if to < old or (to >= 1.25 * old and not worrying) else old
            if new and new != {k: was.get(k, self.speed_mps) for k in new}:
                how = "slowed further" if any(v < was.get(k, self.speed_mps) for k, v in new.items()) else "sped up"
                return self._radio_order(new, how, est, zones, cycle_s)  # type: ignore[arg-type]
        if worrying or radio:
            return None
        if conf and radio_was:
            j = conf[0]
            self.answered = (j.x, j.y)
            return self._end(f"caution ended: estimate confident, a zone at ({j.x:.0f}, {j.y:.0f}) r {j.r_tau_m:.0f} m "
                             f"(placed to +- {j.placed_std_m:.0f} m, zone +- {j.zone_std_m:.0f} m) accounts for the radio's SINR")
        if radio_was and not radio and est is not None and est.sinr_margin_db < q.sinr_margin_db + q.sinr_hysteresis_db:
            return None  # radio evidence answered only by a zone not yet certain to radio_confident_m
        if sure:
            x, y, r = sure[0]
            return self._end(f"caution ended: estimate confident, a zone at ({x:.0f}, {y:.0f}) r {r:.0f} m "
                             f"explains the loss")
        return self._end(f"caution ended: loss below {q.min_rise_p:.0%} on every vehicle")

    def _still_answers(self, j: JammerEstimate) -> bool:
        """``j`` is the jammer whose confident estimate ended the last radio caution (its centre within its
        zone of that one's), and it is still certain to ``radio_confident_hold_m``."""
        if self.answered is None or j.placed_std_m > self.params.radio_confident_hold_m:
            return False
        return math.dist((j.x, j.y), self.answered) <= max(j.r_tau_m, j.placed_std_m)

    def _end(self, reason: str) -> SpeedOrder:
        self.active, self.speed_mps, self.each = False, None, None
        self.streak.clear()
        if self.blind:
            return SpeedOrder(self.params.blind_mps, f"{reason}; back to the blind cruise {self.params.blind_mps:.1f} m/s")
        return SpeedOrder(None, f"{reason}; back to the planned cruise")

    def _why_unsure(self, est: Estimate | None, radio: bool = False) -> str:
        if est is None or not est.informative or not est.jammers:
            return "no informative estimate"
        if radio:
            j = min(est.jammers, key=lambda k: k.placed_std_m)
            return (f"no jammer placed to {self.params.radio_confident_m:g} m (best: ({j.x:.0f}, {j.y:.0f}) "
                    f"+- {j.placed_std_m:.0f} m, zone +- {j.zone_std_m:.0f} m)")
        j = est.jammers[0]
        return (f"no estimate certain to {self.params.max_zone_std_m:g} m (best: ({j.x:.0f}, {j.y:.0f}) "
                f"+- {j.zone_std_m:.0f} m)")


def _span(each: dict[int, float]) -> str:
    lo, hi = min(each.values()), max(each.values())
    return f"{lo:.1f} m/s" if hi - lo < 0.05 else f"{lo:.1f}-{hi:.1f} m/s (each by its own radio's margin)"


def _pct(counts: tuple[int, int]) -> str:
    return f"{LossTrend.share(counts):.0%} of {counts[1]}"
