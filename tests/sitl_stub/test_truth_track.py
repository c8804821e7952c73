"""The truth file's track stays bounded over a long run (a --speed 1000 run grew to 11.7 GB); the closest
two airborne vehicles came is measured at every step, in 3-D."""
from __future__ import annotations

import json

import numpy as np

from sitl_stub.truth import TRACK_MAX_POINTS, TRACK_PERIOD_S, TruthRecorder
from sitl_stub.world import World


def test_track_is_thinned_not_cut_and_stays_on_the_path() -> None:
    world = World(np.array([[0.0, 0.0], [0.0, 5.0]]), [], 0.5, speed_mps=5.0)
    rec = TruthRecorder(world, [], 0.5, 20.0)
    hours, v = 3, np.array([0.5, 0.25])  # m/s, a steady drift: position is v * t
    t, longest = 0.0, 0
    for _ in range(int(hours * 3600 / TRACK_PERIOD_S)):
        t += TRACK_PERIOD_S
        world.pos += v * TRACK_PERIOD_S
        rec.observe(world, t)
        longest = max(longest, len(rec.tracks[0]))
    assert longest <= TRACK_MAX_POINTS
    for k, track in enumerate(rec.tracks):
        arr = np.array(track)
        # The whole run is still there, from the start to (one period before) the end,
        # at one steady, coarser period: thinned twice over three hours (1 s -> 2 s -> 4 s).
        assert arr[0, 0] == 0.0 and arr[-1, 0] >= hours * 3600 - rec.track_period_s
        assert rec.track_period_s == 4 * TRACK_PERIOD_S
        assert np.allclose(np.diff(arr[:, 0]), rec.track_period_s)
        start = np.array([0.0, 5.0 * k])
        assert np.allclose(arr[:, 1:], start + arr[:, :1] * v, atol=1e-2)
    # The document written once a second is bounded too.
    doc = json.dumps({"tracks": rec.tracks})
    assert len(doc) < 60 * TRACK_MAX_POINTS * len(rec.tracks)


def test_separation_is_the_closest_two_airborne_vehicles_came_in_3d() -> None:
    # 1 and 2 on the ground 3 m apart (not flying: not counted); 3 in the air 40 m east of 1
    world = World(np.array([[0.0, 0.0], [3.0, 0.0], [40.0, 0.0]]), [], 0.5, speed_mps=5.0)
    world.alt[2] = 30.0
    rec = TruthRecorder(world, [], 0.5, 20.0)
    assert rec.separation is None and rec.document(world, [], 0.0)["min_separation_m"] is None  # one in the air
    world.alt[0] = 26.0  # 1 climbs: 40 m east and 4 m below 3
    rec.observe(world, 1.0)
    assert rec.min_separation_m == np.hypot(40.0, 4.0) and rec.separation == {"sysids": [1, 3], "t_s": 1.0}
    world.alt[1], world.pos[1] = 30.0, (37.0, 0.0)  # 2 flies beside 3, 3 m away: the closest, at t = 2
    rec.observe(world, 2.0)
    world.pos[1] = (0.0, 200.0)  # and away again: the smallest stays
    rec.observe(world, 3.0)
    assert rec.min_separation_m == 3.0 and rec.separation == {"sysids": [2, 3], "t_s": 2.0}
    assert json.loads(json.dumps(rec.document(world, [], 3.0)))["min_separation_m"] == 3.0
