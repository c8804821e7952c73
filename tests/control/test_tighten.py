"""Tightening (issue 14): as a zone shrinks the swarm gets shorter paths that are still
safe, and no vehicle whose path is safe is ever sent back."""
from __future__ import annotations

import math

import numpy as np

from gcs.control import planner, tighten
from gcs.control.controller import ControlParams, Controller, VehicleView
from models.estimator.snapshot import Snapshot
from tests.control.helpers import Fixed


def _snap(pos: np.ndarray, t: float) -> Snapshot:
    return Snapshot(pos, np.zeros_like(pos), np.zeros(len(pos)), np.zeros(len(pos)), 20.0, 0.5, 1.0, 100, t)


def _views(pos: np.ndarray, ctl: Controller, seq: int = 1) -> list[VehicleView]:
    return [VehicleView(i + 1, float(x), float(y), True, seq, False, ctl.versions.get(i + 1, 0), 0.0) for i, (x, y) in enumerate(pos)]


def _fly(ctl: Controller, pos: np.ndarray, metres: float) -> np.ndarray:
    """Each vehicle ``metres`` along what is ahead of it."""
    out = pos.copy()
    for i, v in enumerate(_views(pos, ctl)):
        out[i] = tighten.lead_point((v.x, v.y), ctl.remaining(v), metres)[0]
    return out


def test_a_shrinking_zone_gives_shorter_paths_that_stay_safe_and_keep_going_on() -> None:
    est = Fixed()
    ctl = Controller(ControlParams(target=(300.0, 0.0)), est)
    pos = np.array([[100.0, -10.0], [100.0, 0.0], [100.0, 10.0]])
    ctl.tick(0.0, _snap(pos, 0.0), _views(pos, ctl), start=True)
    est.set(150.0, 0.0, std=15.0)  # wide: about 52 m, its edge right ahead of the swarm
    wide = ctl.tick(0.5, _snap(pos, 0.5), _views(pos, ctl), start=False)
    assert {r.sysid for r in wide.uploads} == {1, 2, 3} and all(r.urgent for r in wide.uploads)
    pos = _fly(ctl, pos, 10.0)
    est.set(150.0, 0.0, std=1.0)  # the estimate sharpens: the zone's median follows over a few ticks
    old = {v.sysid: (np.array([v.x, v.y]), ctl.remaining(v)) for v in _views(pos, ctl)}
    got: dict[int, list[tuple[float, float]]] = {}
    for t in np.arange(1.0, 8.0, 0.5):
        d = ctl.tick(float(t), _snap(pos, float(t)), _views(pos, ctl), start=False)
        for r in d.uploads:
            assert r.reason == "tighten" and not r.urgent
            got[r.sysid] = r.waypoints
    assert set(got) == {1, 2, 3}
    for s, wps in got.items():
        here, ahead = old[s]
        new = np.array(wps)
        assert planner.path_length(here, new) < planner.path_length(here, ahead) - 5.0  # shorter by more than jitter
        assert not planner.path_threatened(here, new, ctl.zones)  # and still outside every zone
        heading = tighten.heading_from(here, ahead)
        assert float(np.dot(tighten.heading_from(here, new), heading)) > 0.0  # on, not back
    assert all(z.radius_m < 30.0 for z in ctl.zones)


def _looping(heading_north: bool) -> tuple[Controller, np.ndarray]:
    """One vehicle at the origin on a safe path to (0, -300) that first goes 50 m north (or
    straight south); no zone anywhere, so a straight path would be much shorter."""
    ctl = Controller(ControlParams(target=(0.0, -300.0)), Fixed())
    pos = np.array([[0.0, 0.0]])
    ctl.goals[1] = (0.0, -300.0)
    loop = [[0.0, 50.0], [40.0, 50.0], [40.0, -300.0], [0.0, -300.0]] if heading_north else [[80.0, -150.0], [0.0, -300.0]]
    ctl.new_path(1, np.array(loop))
    return ctl, pos


def test_no_plan_turns_back_a_vehicle_whose_path_is_safe() -> None:
    ctl, pos = _looping(heading_north=True)
    for t in np.arange(0.0, 10.0, 0.5):
        d = ctl.tick(float(t), _snap(pos, float(t)), _views(pos, ctl), start=False)
        assert d.uploads == [], d.uploads  # 95 m shorter straight south, but that is back
    ctl, pos = _looping(heading_north=False)  # the same, heading on: it takes the shorter path
    d = ctl.tick(0.0, _snap(pos, 0.0), _views(pos, ctl), start=False)
    assert [r.reason for r in d.uploads] == ["tighten"]


def test_keeps_on_and_worth_it() -> None:
    assert tighten.keeps_on((0.0, 0.0), (1.0, 0.0), np.array([[10.0, 9.0]]))
    assert not tighten.keeps_on((0.0, 0.0), (1.0, 0.0), np.array([[-1.0, 9.0]]))
    assert tighten.keeps_on((0.0, 0.0), (0.0, 0.0), np.array([[-10.0, 0.0]]))  # standing still: any way
    assert tighten.worth_it(300.0, 290.0, 4.0, 0.02) and not tighten.worth_it(300.0, 297.0, 4.0, 0.02)
    pt, h = tighten.lead_point((0.0, 0.0), np.array([[10.0, 0.0], [10.0, 10.0]]), 15.0)
    assert np.allclose(pt, [10.0, 5.0]) and np.allclose(h, [0.0, 1.0])
    assert math.isclose(float(np.linalg.norm(tighten.lead_point((0.0, 0.0), np.array([[3.0, 4.0]]), 99.0)[0])), 5.0)
