"""The local frame across the antimeridian and towards the poles (issue 13, item 12).

Longitudes wrap both ways: a vehicle 200 m east of a home at 179.999 E is at 179.9976 W
and 200 m east, not 38,000 km west; waypoints are built at longitudes in [-180, 180).
Homes are supported up to ``MAX_ABS_LAT_DEG`` (85) degrees north or south; beyond, one
line of error. A mission is flown across 180 degrees by the stub and the GCS.
"""
from __future__ import annotations

from pathlib import Path

import pytest

from gcs.fleet.plan import MissionPlan
from models.world.geo import MAX_ABS_LAT_DEG, Home, wrap_lon
from tests.reliability.helpers import service, small_scenario, step_until, stub_process


@pytest.mark.parametrize("lon", [179.999, -179.999, 0.0])
@pytest.mark.parametrize("lat", [0.0, 60.0, -MAX_ABS_LAT_DEG, MAX_ABS_LAT_DEG])
def test_round_trip_both_ways_across_the_antimeridian(lat: float, lon: float) -> None:
    home = Home(lat, lon)
    for x, y in [(200.0, 0.0), (-200.0, 30.0), (1500.0, -1500.0)]:
        la, lo = home.to_global(x, y)
        assert -180.0 <= lo < 180.0
        assert home.to_local(la, lo) == pytest.approx((x, y), abs=1e-3)


def test_a_point_just_east_of_180_is_near() -> None:
    home = Home(10.0, 179.999)
    x, y = home.to_local(10.0, -179.999)
    assert x == pytest.approx(219.0, abs=1.0) and y == pytest.approx(0.0)


def test_waypoints_across_180_are_valid_longitudes() -> None:
    plan = MissionPlan.of(Home(10.0, 179.999), 30.0, [(100.0, 0.0), (400.0, 0.0)])
    lons = [it.y for it in plan.items()[1:]]
    assert all(-1_800_000_000 <= lon < 1_800_000_000 for lon in lons), lons
    assert lons[-1] < 0  # west longitude: across the line


@pytest.mark.parametrize("lat", [MAX_ABS_LAT_DEG + 0.1, -90.0, float("nan")])
def test_homes_nearer_the_poles_are_refused_in_one_line(lat: float) -> None:
    with pytest.raises(ValueError, match="latitude"):
        Home(lat, 0.0)
    assert wrap_lon(540.0) == -180.0


def test_a_swarm_flies_across_the_antimeridian(tmp_path: Path) -> None:
    sc = small_scenario(n=2, target_x=150.0, home={"lat": 10.0, "lon": 179.9995, "alt_m": 20.0})
    with stub_process(sc, tmp_path, 20.0) as stub:
        with service(sc, stub.base) as svc:
            ok = step_until(svc, lambda: svc.station.reached == frozenset(svc.swarm.vehicles) and len(svc.swarm.vehicles) == 2, 40.0)
            xs = [v.fix.x for v in svc.swarm.vehicles.values() if v.fix is not None]
            lons = [v.fix.lon for v in svc.swarm.vehicles.values() if v.fix is not None]
    assert ok, xs
    assert all(x == pytest.approx(150.0, abs=15.0) for x in xs), xs
    assert all(lon < 0 for lon in lons), lons  # they are west of 180 now, and 150 m east of home
