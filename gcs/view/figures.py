"""The paper's figures of a run (matplotlib, Agg; no display needed).

- ``snapshots.png`` in the style of the paper's Fig. 5: one panel every 10 s with the
  contours of P (black lines), the true danger disc filled black (P > P_tau, radius
  r_tau), the predicted jammer as a red circle of the predicted r_tau at the
  predicted position, the vehicles as red dots with their sysids (a jammed one
  crossed out and labelled), the tracks they flew so far (grey), the paths the GCS
  last sent them (orange, dashed), their communication links as blue lines between
  vehicles within comm range, and the target at that time (a ``set-target`` moves
  it) as a green circle; axes in metres east and north of home.
- ``error-vs-distance.png``: the GCS's jammer position error against the swarm's
  distance to the jammer (and both over time).

Inputs are plain: a ``gcs.view.track.Track`` (from a ``.tlog`` or filled live) and a
``World`` (the truth the GCS never saw, from the scenario).
"""
from __future__ import annotations

import json
import math
from collections.abc import Iterator
from dataclasses import dataclass, replace
from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402
from matplotlib.axes import Axes  # noqa: E402
from matplotlib.figure import Figure  # noqa: E402
from matplotlib.patches import Circle  # noqa: E402

from gcs.view.track import Track, read_tlog  # noqa: E402
from models.estimator.gcn_posterior import CHI2_2_90  # noqa: E402
from models.estimator.snapshot import JammerEstimate  # noqa: E402
from models.world.geo import Home  # noqa: E402
from models.world.jamming import Jammer, disruption  # noqa: E402
from models.world.scenario import Scenario, ScenarioError, load_scenario, parse_scenario  # noqa: E402

SNAPSHOT_EVERY_S = 10.0  # paper, Fig. 5: "snapshots ... saved every 10 seconds"
MAX_PANELS = 16
CONTOUR_LEVELS = (0.05, 0.1, 0.2, 0.3, 0.4)
MARGIN_M = 15.0
STATED_90 = math.sqrt(CHI2_2_90)  # the 90 % radius of a 2-D Gaussian, in stds (2.146)


@dataclass(frozen=True)
class World:
    """What the figures need of the truth: jammers, thresholds, comm range, target, home."""

    jammers: list[Jammer]
    p_tau: float = 0.5
    k: float = 1.0
    comm_range_m: float = 20.0
    target: tuple[float, float] = (300.0, 0.0)
    home: Home = Home(36.3725, 127.3604, 30.0)
    jammed: frozenset[int] = frozenset()  # sysids the truth says were jammed

    @classmethod
    def from_scenario(cls, s: Scenario) -> "World":
        return cls(
            jammers=s.jammer_list(), p_tau=s.world.p_tau, k=s.world.k, comm_range_m=s.world.comm_range_m,
            target=(s.target.x, s.target.y), home=Home(s.home.lat, s.home.lon, s.home.alt_m),
        )

    def r_tau(self, j: Jammer) -> float:
        return j.r_tau(self.p_tau)


def snapshot_times(track: Track, every_s: float = SNAPSHOT_EVERY_S, max_panels: int = MAX_PANELS) -> list[float]:
    """Every ``every_s`` from when all vehicles are heard to the last sample (a multiple of it if too many)."""
    _, t1 = track.span
    firsts = [samples[0][0] for samples in track.positions.values() if samples]
    t0 = float(math.ceil(max(firsts))) if firsts else 0.0
    t0 = min(t0, t1)
    step = every_s * max(1, math.ceil((t1 - t0) / every_s / max(max_panels - 1, 1)))
    n = int((t1 - t0) // step) + 1
    return [t0 + i * step for i in range(n)]


def _extent(track: Track, world: World) -> tuple[float, float, float, float]:
    xs = [world.target[0]] + [j.x for j in world.jammers]
    ys = [world.target[1]] + [j.y for j in world.jammers]
    for samples in track.positions.values():
        xs += [s[1] for s in samples]
        ys += [s[2] for s in samples]
    for j in world.jammers:  # the whole danger disc
        r = world.r_tau(j)
        xs += [j.x - r, j.x + r]
        ys += [j.y - r, j.y + r]
    return min(xs) - MARGIN_M, max(xs) + MARGIN_M, min(ys) - MARGIN_M, max(ys) + MARGIN_M


Field = tuple[np.ndarray, np.ndarray, np.ndarray]  # x grid, y grid, P (m, m, -)


def _field(world: World, ext: tuple[float, float, float, float]) -> Field | None:
    """P on a grid over the panel (computed once for all panels)."""
    if not world.jammers:
        return None
    gx = np.linspace(ext[0], ext[1], 300)
    gy = np.linspace(ext[2], ext[3], max(int(300 * (ext[3] - ext[2]) / (ext[1] - ext[0])), 50))
    xx, yy = np.meshgrid(gx, gy)
    return xx, yy, disruption(np.stack([xx, yy], axis=-1), world.jammers)


def _draw_field(ax: Axes, world: World, field: Field | None) -> None:
    """Contours of P and the danger zone P > P_tau filled black."""
    if field is None:
        return
    xx, yy, p = field
    levels = [v for v in CONTOUR_LEVELS if v < world.p_tau]
    if levels:
        ax.contour(xx, yy, p, levels=levels, colors="black", linewidths=0.5)
    ax.contourf(xx, yy, p, levels=[world.p_tau, 1.0], colors="black")


def _draw_paths(ax: Axes, track: Track, t: float) -> None:
    """Each vehicle's track flown so far (grey) and the path last sent to it (orange, dashed)."""
    for sysid in sorted(track.positions):
        flown = track.track_until(sysid, t)
        if len(flown) > 1:
            ax.plot(flown[:, 0], flown[:, 1], color="0.55", linewidth=0.6, zorder=2)
        plan = track.plan_at(sysid, t)
        if plan and len(flown):
            pts = np.vstack([flown[-1:], np.array(plan, dtype=float)])
            ax.plot(pts[:, 0], pts[:, 1], color="tab:orange", linewidth=0.7, linestyle="--", zorder=2)


def _draw_vehicles(ax: Axes, pos: dict[int, tuple[float, float]], world: World, ended: set[int]) -> None:
    """Vehicles at their positions; jammed where P > P_tau there, or (``ended``: heard no more)
    where the truth says it was jammed: the last position heard may be just outside."""
    if not pos:
        return
    ids = list(pos)
    xy = np.array([pos[i] for i in ids])
    jammed = disruption(xy, world.jammers) > world.p_tau if world.jammers else np.zeros(len(ids), bool)
    jammed |= np.array([i in world.jammed and i in ended for i in ids])
    for k, sysid in enumerate(ids):
        label = f"{sysid} jammed" if jammed[k] else str(sysid)
        ax.annotate(label, xy[k], xytext=(2, 2), textcoords="offset points", fontsize=5,
                    color="darkred" if jammed[k] else "black", zorder=6)
    for a in range(len(ids)):
        for b in range(a + 1, len(ids)):
            if not (jammed[a] or jammed[b]) and np.linalg.norm(xy[a] - xy[b]) <= world.comm_range_m:
                ax.plot(xy[[a, b], 0], xy[[a, b], 1], color="tab:blue", linewidth=0.8, zorder=3)
    ax.scatter(xy[~jammed, 0], xy[~jammed, 1], s=14, color="red", zorder=4)
    if jammed.any():
        ax.scatter(xy[jammed, 0], xy[jammed, 1], s=30, color="red", marker="x", zorder=4)


def _draw_panel(ax: Axes, track: Track, world: World, t: float, ext: tuple[float, float, float, float],
                field: Field | None) -> None:
    _draw_field(ax, world, field)
    target = track.target_at(t) or world.target
    ax.add_patch(Circle(target, max(world.comm_range_m / 4, 3.0), fill=False, color="green", linewidth=1.5))
    _draw_paths(ax, track, t)
    est = track.estimate_at(t)
    if est is not None and est.jammers:
        style = "-" if est.informative else "--"  # dashed: a guess, no vehicle measures any loss yet
        for j in est.jammers:
            ax.add_patch(Circle((j.x, j.y), max(j.r_tau_m, 0.5), fill=False, color="red", linewidth=1.2,
                                linestyle=style, zorder=5))
            ax.plot([j.x], [j.y], marker="+", color="red", markersize=6, zorder=5)
    ended = {s for s, samples in track.positions.items() if samples and samples[-1][0] <= t}
    _draw_vehicles(ax, track.positions_at(t), world, ended)
    ax.set_xlim(ext[0], ext[1])
    ax.set_ylim(ext[2], ext[3])
    ax.set_aspect("equal")
    ax.tick_params(labelsize=6)
    ax.set_xlabel("x east (m)", fontsize=6, labelpad=1)
    ax.set_ylabel("y north (m)", fontsize=6, labelpad=1)


def draw_snapshots(track: Track, world: World, path: str | Path, every_s: float = SNAPSHOT_EVERY_S) -> Path:
    """Write the Fig. 5-style grid of snapshots to ``path`` (PNG); returns the path."""
    times = snapshot_times(track, every_s)
    ext = _extent(track, world)
    aspect = (ext[3] - ext[2]) / (ext[1] - ext[0])
    ncols = min(len(times), 2 if aspect < 0.35 else 4)
    nrows = math.ceil(len(times) / ncols)
    width = 16.0
    panel_h = width / ncols * aspect + 0.45
    fig, axes = plt.subplots(nrows, ncols, figsize=(width, max(panel_h * nrows, 2.5)), squeeze=False)
    field = _field(world, ext)
    for i, ax in enumerate(axes.flat):
        if i >= len(times):
            ax.axis("off")
            continue
        _draw_panel(ax, track, world, times[i], ext, field)
        ax.set_title(f"({_panel_letter(i)}) t = {times[i]:.0f} s", fontsize=8)
    fig.suptitle("jammer contours of P (black), danger zone P > P_tau (filled), predicted jammer (red circle), "
                 "UAVs (red, sysid; x: jammed), flown (grey), sent path (orange), links (blue), target (green)", fontsize=9)
    _grid_layout(fig, nrows, ncols)
    out = Path(path)
    fig.savefig(out, dpi=110)
    plt.close(fig)
    return out


# Room (inches) the snapshot grid leaves round its panels: the 6-point tick labels left of
# and below each panel, its 8-point title above it, the 9-point suptitle over the grid.
# Fixed, where tight_layout measured every label (a second's drawing of a 16-panel grid).
_ROOM_IN = {"left": 0.55, "right": 0.1, "bottom": 0.45, "top": 0.5, "wspace": 0.6, "hspace": 0.65}


def _grid_layout(fig: Figure, nrows: int, ncols: int) -> None:
    """Place an ``nrows`` x ``ncols`` grid of panels with the fixed room of ``_ROOM_IN``."""
    w, h = fig.get_size_inches()
    r = _ROOM_IN
    left, right, bottom, top = r["left"] / w, 1.0 - r["right"] / w, r["bottom"] / h, 1.0 - r["top"] / h
    ax_w = max(((right - left) * w - (ncols - 1) * r["wspace"]) / ncols, 0.1)
    ax_h = max(((top - bottom) * h - (nrows - 1) * r["hspace"]) / nrows, 0.1)
    fig.subplots_adjust(left=left, right=right, bottom=bottom, top=top,
                        wspace=r["wspace"] / ax_w, hspace=r["hspace"] / ax_h)


def _panel_letter(i: int) -> str:
    return chr(ord("a") + i) if i < 26 else str(i + 1)


def _scored(track: Track, world: World) -> Iterator[tuple[float, JammerEstimate, np.ndarray]]:
    """The estimates the error plot scores: (t s, the most confident jammer, the swarm's centroid
    then); none where the run has no true jammer to score against."""
    if not world.jammers:
        return
    for t, est in track.estimates:
        centre = track.centroid_at(t)
        if est.jammers and centre is not None:
            yield t, est.jammers[0], centre


def error_series(track: Track, world: World) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(t s, position error m of the most confident estimate, swarm centroid to that jammer m)."""
    ts, errs, dists = [], [], []
    truth = np.array([[j.x, j.y] for j in world.jammers], dtype=float).reshape(-1, 2)
    for t, jam, centre in _scored(track, world):
        d = np.linalg.norm(truth - [jam.x, jam.y], axis=1)
        nearest = int(np.argmin(d))
        ts.append(t)
        errs.append(float(d[nearest]))
        dists.append(float(np.linalg.norm(truth[nearest] - centre)))
    return np.array(ts), np.array(errs), np.array(dists)


def stated_series(track: Track, world: World) -> tuple[np.ndarray, np.ndarray]:
    """(t s, the radius (m) of the circle that holds the most confident estimate's stated 90 %
    position region) for the estimates ``error_series`` scores: ``sqrt(chi2_2(0.9)) = 2.146``
    times the std of its longer axis.
    Where the error line runs above it, the estimate was surer of itself than it had cause to be."""
    rows = [(t, STATED_90 * jam.pos_std_m) for t, jam, _ in _scored(track, world)]
    return np.array([r[0] for r in rows]), np.array([r[1] for r in rows])


def draw_error_vs_distance(track: Track, world: World, path: str | Path) -> Path:
    """Write the estimate-error plot to ``path`` (PNG); returns the path."""
    t, err, dist = error_series(track, world)
    fig, (a, b) = plt.subplots(1, 2, figsize=(12, 4.5))
    if len(t):
        sc = a.scatter(dist, err, c=t, s=8, cmap="viridis")
        fig.colorbar(sc, ax=a, label="t (s)")
        b.plot(t, err, color="red", label="position error (m)")
        ts, r90 = stated_series(track, world)
        ok = np.isfinite(r90) & (r90 > 0)
        if ok.any():
            b.plot(ts[ok], r90[ok], color="red", linestyle=":", label="stated 90 % radius (m)")
        b.plot(t, dist, color="black", linestyle="--", label="swarm to jammer (m)")
        b.legend(fontsize=8)
        if err.max() > 50 * max(err.min(), 0.1):  # a far-off early guess would flatten the rest
            for ax in (a, b):
                ax.set_yscale("log")
    else:
        a.text(0.5, 0.5, "no estimates in this run", ha="center", transform=a.transAxes)
    a.set_xlabel("distance from swarm centroid to the jammer (m)")
    a.set_ylabel("jammer position error (m)")
    a.set_title("estimate error against distance to the jammer", fontsize=9)
    b.set_xlabel("t (s)")
    b.set_title("over time", fontsize=9)
    fig.tight_layout()
    out = Path(path)
    fig.savefig(out, dpi=110)
    plt.close(fig)
    return out


# --- a run folder: run.tlog plus the truth (scenario.json, else truth.json) ----------


class FigureError(ValueError):
    """The run's files cannot be used for figures; one line naming the file and why."""


def world_of_run(run_dir: str | Path, scenario_file: str | Path | None = None) -> World:
    """The truth of a run: ``scenario_file``, else the folder's scenario.json, else truth.json;
    the vehicles jammed from truth.json when it is there."""
    world = _world_of_run(run_dir, scenario_file)
    truth = Path(run_dir) / "truth.json"
    try:
        vehicles = json.loads(truth.read_text(encoding="utf-8")).get("vehicles", {}) if truth.exists() else {}
        jammed = frozenset(int(s) for s, v in vehicles.items() if isinstance(v, dict) and v.get("jammed"))
    except (OSError, ValueError, AttributeError):
        jammed = frozenset()
    return replace(world, jammed=jammed)


def _world_of_run(run_dir: str | Path, scenario_file: str | Path | None = None) -> World:
    """The jammers and world of a run: ``scenario_file``, else scenario.json, else truth.json."""
    run_dir = Path(run_dir)
    try:
        if scenario_file is not None:
            return World.from_scenario(load_scenario(scenario_file))
        if (run_dir / "scenario.json").exists():
            return World.from_scenario(load_scenario(run_dir / "scenario.json"))
    except ScenarioError as e:
        raise FigureError(str(e)) from None
    truth = run_dir / "truth.json"
    if not truth.exists():
        raise FigureError(f"{run_dir}: no scenario.json or truth.json to take the true jammers from (give --scenario)")
    try:
        doc = json.loads(truth.read_text(encoding="utf-8"))
        scen = parse_scenario({"jammers": [{"x": j["x"], "y": j["y"], "A": j["A"]} for j in doc["jammers"]],
                               "world": {"p_tau": doc.get("p_tau", 0.5), "comm_range_m": doc.get("comm_range_m", 20.0)}},
                              str(truth))
    except (OSError, ValueError, KeyError, TypeError) as e:
        raise FigureError(f"{truth}: cannot read the true jammers: {e}") from None
    return World.from_scenario(scen)


def run_figures(tlog: str | Path, world: World, out_dir: str | Path) -> list[Path]:
    """snapshots.png and error-vs-distance.png of the run logged in ``tlog``."""
    tlog = Path(tlog)
    try:
        track = read_tlog(tlog, world.home)
    except OSError as e:
        raise FigureError(f"{tlog}: cannot read: {e.strerror or e}") from None
    if not track.positions:
        raise FigureError(f"{tlog}: no vehicle positions (GLOBAL_POSITION_INT) in the log")
    out = Path(out_dir)
    return [draw_snapshots(track, world, out / "snapshots.png"), draw_error_vs_distance(track, world, out / "error-vs-distance.png")]


def snapshots_png(run_dir: str | Path) -> Path:
    """For ``antijam demo``: the figures of the run folder (its run.tlog); returns snapshots.png."""
    run_dir = Path(run_dir)
    return run_figures(run_dir / "run.tlog", world_of_run(run_dir), run_dir)[0]
