"""The truth file's track stays bounded over a long run (a --speed 1000 run grew to 11.7 GB)."""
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
