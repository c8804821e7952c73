"""Figures: the Fig. 5 snapshot grid and the error plot, from synthetic runs and from a .tlog."""
from __future__ import annotations

import json
import time
from pathlib import Path

import matplotlib.image as mpimg
import numpy as np
import pytest
from pymavlink.dialects.v20 import common as mavlink2

from gcs.cli import main
from gcs.view.figures import World, draw_error_vs_distance, draw_snapshots, error_series, snapshot_times, stated_series
from gcs.edge.tlog import TlogSink
from gcs.view.track import Track
from models.world.jamming import Jammer
from models.world.scenario import Scenario
from models.estimator.snapshot import Estimate, JammerEstimate
from tests.edge.helpers import ROOT

WORLD = World.from_scenario(Scenario())  # the paper's: jammer at (150, 4), r_tau 20 m
OFFSETS = np.array([[0, 0], [-8.7, 5], [-8.7, -5], [-17.3, 10], [-17.3, 0], [-17.3, -10]])


def _synthetic_run(duration_s: float = 70.0, step_s: float = 1.0) -> Track:
    """Six vehicles flying east at 4.5 m/s, swerving north past the jammer; estimates converge."""
    tr = Track()
    for t in np.arange(0.0, duration_s + 1e-9, step_s):
        cx = 4.5 * t
        cy = 40.0 * np.exp(-((cx - 150.0) / 40.0) ** 2)
        for i, (dx, dy) in enumerate(OFFSETS):
            tr.add_position(i + 1, float(t), cx + dx, cy + dy)
        err = 60.0 / (1.0 + t / 10.0)
        tr.add_estimate(float(t), Estimate([JammerEstimate(150.0 + err, 4.0 - err / 2, 0.966, 20.0)], informative=t > 5))
    tr.sort()
    return tr


def _colour_share(img: np.ndarray, rgb: tuple[float, float, float], tol: float = 0.2) -> float:
    return float(np.mean(np.all(np.abs(img[..., :3] - np.array(rgb)) < tol, axis=-1)))


def test_snapshots_every_10_s() -> None:
    tr = _synthetic_run(70.0)
    assert snapshot_times(tr) == [0.0, 10.0, 20.0, 30.0, 40.0, 50.0, 60.0, 70.0]  # 8 panels, as Fig. 5 (a)-(h)
    long = _synthetic_run(300.0, 5.0)
    times = snapshot_times(long)
    assert len(times) <= 16 and times[1] - times[0] == 20.0


def test_snapshot_grid_shows_the_paper_elements(tmp_path: Path) -> None:
    path = draw_snapshots(_synthetic_run(), WORLD, tmp_path / "snapshots.png")
    img = mpimg.imread(path)
    assert img.shape[1] > 1000 and img.shape[0] > 300
    assert _colour_share(img, (0, 0, 0), 0.1) > 0.005  # contours and the filled danger disc
    assert _colour_share(img, (1, 0, 0)) > 0.0005  # vehicles, predicted jammer
    assert _colour_share(img, (0.12, 0.47, 0.71), 0.15) > 0.0002  # links (tab:blue)
    assert _colour_share(img, (0, 0.5, 0), 0.2) > 0.0001  # target


def test_links_are_drawn_only_within_comm_range(tmp_path: Path) -> None:
    tr = Track()
    tr.add_position(1, 0.0, 0.0, 0.0)
    tr.add_position(2, 0.0, 45.0, 0.0)  # 45 m apart: no link
    far = mpimg.imread(draw_snapshots(tr, World(jammers=[], target=(90.0, 0.0)), tmp_path / "far.png"))
    tr.positions[2] = [(0.0, 15.0, 0.0)]  # 15 m apart: a link
    near = mpimg.imread(draw_snapshots(tr, World(jammers=[], target=(90.0, 0.0)), tmp_path / "near.png"))
    assert _colour_share(far, (0.12, 0.47, 0.71), 0.15) == 0.0
    assert _colour_share(near, (0.12, 0.47, 0.71), 0.15) > 0.0


def test_error_against_distance(tmp_path: Path) -> None:
    tr = _synthetic_run()
    t, err, dist = error_series(tr, WORLD)
    assert len(t) == 71
    assert err[0] > 60.0 and err[-1] < 10.0  # the synthetic estimate converges
    assert abs(dist[0] - np.hypot(150.0 + 11.5, 4.0 - 2.5)) < 2.0  # centroid near (-11.5, 2.5) at t=0
    img = mpimg.imread(draw_error_vs_distance(tr, WORLD, tmp_path / "err.png"))
    assert img.shape[0] > 300
    two = World(jammers=[Jammer(150.0, 4.0, 0.966), Jammer(60.0, -30.0, 0.95)])
    _, err2, _ = error_series(tr, two)
    assert np.allclose(err2, err)  # matched to the nearest true jammer


def test_the_error_plot_draws_the_stated_90_percent_radius_beside_the_error(tmp_path: Path) -> None:
    tr = Track()
    for t in np.arange(0.0, 40.0, 1.0):
        for i, (dx, dy) in enumerate(OFFSETS):
            tr.add_position(i + 1, float(t), 4.5 * t + dx, dy)
        std = 30.0 / (1.0 + t / 5.0)
        tr.add_estimate(float(t), Estimate([JammerEstimate(160.0, 4.0, 0.966, 20.0, cov_xy=np.diag([std**2, (std / 2) ** 2]))]))
    tr.sort()
    t, r90 = stated_series(tr, WORLD)
    assert len(t) == len(error_series(tr, WORLD)[0]) == 40
    assert r90[0] == pytest.approx(2.146 * 30.0, rel=1e-3) and r90[-1] == pytest.approx(2.146 * 30.0 / 8.8, rel=1e-3)
    assert len(stated_series(tr, World(jammers=[], target=(90.0, 0.0)))[0]) == 0  # no truth: nothing is scored
    red = lambda name, with_std: _colour_share(mpimg.imread(draw_error_vs_distance(  # noqa: E731
        tr if with_std else _without_std(tr), WORLD, tmp_path / name)), (1, 0, 0))
    assert red("with.png", True) > red("without.png", False)  # the dotted radius line is drawn


def _without_std(track: Track) -> Track:
    out = Track(positions=track.positions)
    for t, est in track.estimates:
        j = est.jammers[0]
        out.add_estimate(t, Estimate([JammerEstimate(j.x, j.y, j.A, j.r_tau_m, cov_xy=np.zeros((2, 2)))]))
    return out


def _tlog_of(track: Track, path: Path) -> None:
    mavs = {s: mavlink2.MAVLink(None, srcSystem=s, srcComponent=1) for s in track.positions}
    wall0 = time.time()
    with TlogSink(path, flush_s=0.05) as sink:
        for s, samples in track.positions.items():
            for t, x, y in samples:
                lat, lon = WORLD.home.to_global(x, y)
                m = mavs[s].global_position_int_encode(int(t * 1000), int(round(lat * 1e7)), int(round(lon * 1e7)), 30000, 30000, 0, 0, 0, 0)
                sink.on_mavlink(bytes(m.pack(mavs[s])), wall0 + t, outgoing=False)
        for t, est in track.estimates:
            sink.on_estimate(t, est)


def test_antijam_plot_from_a_tlog(tmp_path: Path, capsys) -> None:
    run = tmp_path / "run"
    run.mkdir()
    _tlog_of(_synthetic_run(), run / "run.tlog")
    (run / "scenario.json").write_text(Scenario().model_dump_json(), encoding="utf-8")
    assert main(["plot", str(run)]) == 0
    assert "6 vehicles, 71 estimates, t 0..70 s" in capsys.readouterr().out
    for name in ("snapshots.png", "error-vs-distance.png"):
        img = mpimg.imread(run / name)
        assert img.shape[0] > 300
    assert _colour_share(mpimg.imread(run / "snapshots.png"), (1, 0, 0)) > 0.0005


def test_antijam_plot_bad_input_is_one_line_exit_2(tmp_path: Path, capsys) -> None:
    def plot(*args: str) -> tuple[int, str]:
        rc = main(["plot", *args])
        return rc, capsys.readouterr().err

    rc, err = plot(str(tmp_path / "nothing.tlog"))
    assert rc == 2 and "nothing.tlog: no such file" in err and err.count("\n") == 1
    (tmp_path / "x.tlog").write_bytes(b"\x00" * 100)
    rc, err = plot(str(tmp_path / "x.tlog"))
    assert rc == 2 and "no scenario.json or truth.json" in err
    rc, err = plot(str(tmp_path / "x.tlog"), "--scenario", str(ROOT / "scenarios" / "paper.toml"))
    assert rc == 2 and "no vehicle positions" in err and err.count("\n") == 1
    rc, err = plot(str(tmp_path / "x.tlog"), "--every", "0")
    assert rc == 2 and "--every" in err


def test_plot_takes_the_truth_from_truth_json(tmp_path: Path, capsys) -> None:
    _tlog_of(_synthetic_run(20.0), tmp_path / "run.tlog")
    truth = {"jammers": [{"x": 150.0, "y": 4.0, "A": 0.966, "r_tau_m": 20.0}], "p_tau": 0.5, "comm_range_m": 20.0}
    (tmp_path / "truth.json").write_text(json.dumps(truth), encoding="utf-8")
    assert main(["plot", str(tmp_path / "run.tlog"), "--out", str(tmp_path / "figs")]) == 0
    assert (tmp_path / "figs" / "snapshots.png").exists() and (tmp_path / "figs" / "error-vs-distance.png").exists()


def test_the_log_gives_back_the_paths_sent_and_the_target_after_set_target(tmp_path: Path) -> None:
    """Issue 18: snapshots.png drew no planned paths, and the old target after ``set-target``."""
    from gcs.edge.sink import StatusReport
    from gcs.view.track import read_tlog as read
    from models.world.geo import Home

    home = Home(36.3725, 127.3604)
    veh = mavlink2.MAVLink(None, srcSystem=3, srcComponent=1)
    gcs = mavlink2.MAVLink(None, srcSystem=255, srcComponent=190)
    wps = [(50.0, 10.0), (120.0, -30.0)]

    def pos(t: float) -> bytes:
        lat, lon = home.to_global(2.0 * t, 0.0)
        return bytes(veh.global_position_int_encode(int(t * 1000), int(lat * 1e7), int(lon * 1e7), 0, 30000, 0, 0, 0, 0).pack(veh))

    def status(t: float, target: tuple[float, float]) -> StatusReport:
        return StatusReport(t=t, tick=1, vehicles=1, lost=[], reached=[], uploads={}, tick_ms=1.0, target=target)

    wall0 = time.time()
    with TlogSink(tmp_path / "run.tlog", flush_s=0.05) as sink:
        for k in range(10):
            t = float(k)
            sink.on_mavlink(pos(t), wall0 + 0.1 * k, outgoing=False)
            sink.on_status(status(t, (300.0, 0.0) if k < 6 else (250.0, 40.0)))
            if k == 4:
                sink.on_mavlink(bytes(gcs.mission_count_encode(3, 1, len(wps), 0).pack(gcs)), wall0 + 0.1 * k, outgoing=True)
                for seq, (x, y) in enumerate(wps):
                    lat, lon = home.to_global(x, y)
                    item = gcs.mission_item_int_encode(3, 1, seq, 6, 16, 0, 1, 0, 0, 0, 0, int(round(lat * 1e7)),
                                                       int(round(lon * 1e7)), 30.0, 0)
                    sink.on_mavlink(bytes(item.pack(gcs)), wall0 + 0.1 * k, outgoing=True)
    track = read(tmp_path / "run.tlog", home)
    assert track.plan_at(3, 3.5) == [] and np.allclose(track.plan_at(3, 4.5), wps, atol=0.05)
    assert track.target_at(2.0) == (300.0, 0.0) and track.target_at(8.0) == (250.0, 40.0)
    assert len(track.track_until(3, 5.0)) == 6
