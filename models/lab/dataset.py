"""Training and evaluation data: simulated swarms passing a jammer, measured as the stub's radios do.

Two generators share one set of rules (``FlightConfig``):

- ``sample_snapshots``: independent snapshots, the paper's data set (100,000 for
  training). Each is a swarm in formation at a random time of a flight past a jammer:
  heading, world offset, spacing, speed, jammer strength and the jammer's bearing and
  clearance are drawn per sample.
- ``sample_flights``: whole flights in time order, for the tracker.

P is never the true value: it is drawn with ``models.world.measurement.measure_p`` (packet
windows of 20 or 100, or 10% log-normal, mixed per sample), and dP/dt is
``rate_from_history`` of two such measurements ``RATE_DT_S`` apart, exactly what the
GCS computes from the telemetry it hears.

Geometry of a sample (why): the jammer is placed by its *clearance* (distance from the
nearest vehicle to the danger-disc edge), log-distributed from ~1 m to ~200 m, because
a swarm that flies sensibly stays outside the disc, and near distances are where the
estimate matters; a few per cent sit slightly inside. Its bearing from the swarm is
mostly ahead or abeam (the swarm flies toward it), sometimes behind (already passed).
"""
from __future__ import annotations

from dataclasses import dataclass, field, replace

import numpy as np
from numpy.typing import NDArray

from models.world.formation import slots
from models.world.jamming import P_EPS, strength_for_radius
from models.world.measurement import RATE_DT_S, measure_p, rate_from_history
from models.estimator.snapshot import Snapshot

# The noise models of the stub's radios, mixed in equal shares by default:
# (kind, packets per window; 0 for non-window noise).
NOISE_MIX: tuple[tuple[str, int], ...] = (("window", 20), ("window", 100), ("lognormal", 0))


@dataclass(frozen=True)
class FlightConfig:
    """Ranges the generators draw from. Uniform draws unless said otherwise."""

    n_vehicles: int = 6  # vehicles per swarm (one N per generated set)
    formation: str = "triangle"  # models.world.formation kind
    spacing_m: tuple[float, float] = (10.0, 15.0)  # formation spacing (m)
    speed_mps: tuple[float, float] = (3.0, 8.0)  # swarm ground speed (m/s)
    r_tau_m: tuple[float, float] = (8.0, 40.0)  # jammer danger radius (m)
    clearance_m: tuple[float, float] = (1.0, 200.0)  # nearest vehicle to disc edge (m), log-uniform
    inside_share: float = 0.03  # share of snapshots with a vehicle up to 3 m inside the disc
    behind_share: float = 0.15  # share with the jammer behind the swarm (already passed)
    world_half_m: float = 1000.0  # swarm centroid anywhere in +-this square (m)
    position_jitter_m: float = 0.5  # formation-keeping error per vehicle (m, std)
    velocity_jitter_mps: float = 0.3  # per-vehicle velocity error (m/s, std)
    noise_kind: str = "mix"  # "mix" (NOISE_MIX), "window", "lognormal" or "exact"
    window_packets: int = 100  # packets per window when noise_kind == "window"
    lognormal_sigma: float = 0.1  # log-normal sigma when noise_kind == "lognormal" (or mixed)
    rate_dt_s: float = RATE_DT_S  # time between the two measurements behind dP/dt (s)
    comm_range_m: float = 20.0  # paper's d (m)
    p_tau: float = 0.5  # loss threshold (paper)
    k: float = 1.0  # jamming constant (paper: 1, known)
    # Shadowing no estimator models: each vehicle's true P times exp(N(0, this)), the same
    # factor for both measurements behind dP/dt (0: none, as in training).
    shadowing_log_std: float = 0.0


@dataclass
class SnapshotSet:
    """S snapshots of N vehicles each, as numpy arrays (ground truth included)."""

    positions: NDArray[np.float64]  # (S, N, 2) m
    velocities: NDArray[np.float64]  # (S, N, 2) m/s
    p: NDArray[np.float64]  # (S, N) measured P
    p_true: NDArray[np.float64]  # (S, N) true P
    dpdt: NDArray[np.float64]  # (S, N) measured dP/dt (1/s), from two measurements
    jammer: NDArray[np.float64]  # (S, 3) true (x m, y m, A)
    r_tau: NDArray[np.float64]  # (S,) true danger radius (m)
    window_packets: NDArray[np.int64]  # (S,) packets per window, 0 for non-window noise
    noise_kind: NDArray[np.str_]  # (S,) "window" / "lognormal" / "exact"
    comm_range_m: float = 20.0
    p_tau: float = 0.5
    k: float = 1.0
    extra: dict = field(default_factory=dict)

    def __len__(self) -> int:
        return int(self.positions.shape[0])

    @property
    def distance_m(self) -> NDArray[np.float64]:
        """(S,) distance from the swarm centroid to the jammer (m): the evaluation's bands."""
        return np.linalg.norm(self.positions.mean(axis=1) - self.jammer[:, :2], axis=-1)

    def snapshot(self, i: int) -> Snapshot:
        """Sample ``i`` as the estimators' input (no ground truth)."""
        wp = int(self.window_packets[i])
        return Snapshot(
            positions=self.positions[i].copy(),
            velocities=self.velocities[i].copy(),
            p=self.p[i].copy(),
            dpdt=self.dpdt[i].copy(),
            comm_range_m=self.comm_range_m,
            p_tau=self.p_tau,
            k=self.k,
            window_packets=wp if wp > 0 else None,
        )

    def subset(self, idx: NDArray[np.int64] | slice) -> "SnapshotSet":
        """The samples at ``idx`` as a new set."""
        return SnapshotSet(
            positions=self.positions[idx], velocities=self.velocities[idx], p=self.p[idx],
            p_true=self.p_true[idx], dpdt=self.dpdt[idx], jammer=self.jammer[idx],
            r_tau=self.r_tau[idx], window_packets=self.window_packets[idx],
            noise_kind=self.noise_kind[idx], comm_range_m=self.comm_range_m,
            p_tau=self.p_tau, k=self.k,
        )


@dataclass
class Flight:
    """One flight past one jammer: snapshots in time order with the truth alongside."""

    snapshots: list[Snapshot]
    jammer: NDArray[np.float64]  # (3,) x m, y m, A
    r_tau: float  # m
    distance_m: NDArray[np.float64]  # (T,) swarm centroid to jammer at each snapshot (m)
    noise_kind: str
    window_packets: int  # 0 for non-window noise
    dt_s: float


# ---------------------------------------------------------------- shared pieces


def _rotation(theta: NDArray[np.float64]) -> NDArray[np.float64]:
    """(S, 2, 2) rotation matrices for angles ``theta`` (rad)."""
    c, s = np.cos(theta), np.sin(theta)
    return np.stack([np.stack([c, -s], -1), np.stack([s, c], -1)], -2)


def _noise_draw(s: int, rng: np.random.Generator, cfg: FlightConfig) -> tuple[NDArray, NDArray]:
    """Per-sample noise kind (S,) and packets per window (S,) as the config asks."""
    if cfg.noise_kind == "mix":
        pick = rng.integers(0, len(NOISE_MIX), size=s)
        kinds = np.array([NOISE_MIX[i][0] for i in pick])
        packets = np.array([NOISE_MIX[i][1] for i in pick], dtype=np.int64)
        return kinds, packets
    if cfg.noise_kind not in ("window", "lognormal", "exact"):
        raise ValueError(f"unknown noise_kind {cfg.noise_kind!r}; known: mix, window, lognormal, exact")
    packets = cfg.window_packets if cfg.noise_kind == "window" else 0
    return np.full(s, cfg.noise_kind), np.full(s, packets, dtype=np.int64)


def _measure(p_true: NDArray, kinds: NDArray, packets: NDArray, rng: np.random.Generator, sigma: float) -> NDArray:
    """Noisy P of shape (S, N), each sample with its own noise model."""
    out = np.empty_like(p_true)
    for kind, n in sorted(set(zip(kinds.tolist(), packets.tolist()))):
        m = (kinds == kind) & (packets == n)
        out[m] = measure_p(p_true[m], rng, kind=kind, window_packets=max(int(n), 1), lognormal_sigma=sigma)
    return out


def _p_of(positions: NDArray, jammer_xy: NDArray, A: NDArray, k: float) -> NDArray:
    """True P (S, N) of vehicles (S, N, 2) from one jammer per sample (models.world.jamming's law)."""
    r = np.linalg.norm(positions - jammer_xy[:, None, :], axis=-1)
    return np.clip(k * A[:, None] ** r, P_EPS, 1.0 - P_EPS)


def _formations(s: int, rng: np.random.Generator, cfg: FlightConfig) -> tuple[NDArray, NDArray, NDArray]:
    """Offsets (S, N, 2) around the centroid, headings (S,) rad, velocities (S, N, 2)."""
    unit = slots(cfg.n_vehicles, cfg.formation, spacing_m=1.0)  # (N, 2), heading +x
    spacing = rng.uniform(*cfg.spacing_m, size=s)
    heading = rng.uniform(0.0, 2 * np.pi, size=s)
    rot = _rotation(heading)
    offsets = np.einsum("sij,nj->sni", rot, unit) * spacing[:, None, None]
    offsets += rng.normal(0.0, cfg.position_jitter_m, size=offsets.shape)
    speed = rng.uniform(*cfg.speed_mps, size=s)
    v = np.stack([np.cos(heading), np.sin(heading)], -1) * speed[:, None]
    vel = np.repeat(v[:, None, :], cfg.n_vehicles, axis=1)
    vel = vel + rng.normal(0.0, cfg.velocity_jitter_mps, size=vel.shape)
    return offsets, heading, vel


def _place_jammers(offsets: NDArray, heading: NDArray, r_tau: NDArray, rng: np.random.Generator, cfg: FlightConfig) -> NDArray:
    """Jammer positions (S, 2) relative to the centroid, at a drawn bearing and clearance."""
    s = offsets.shape[0]
    lo, hi = np.log(cfg.clearance_m[0]), np.log(cfg.clearance_m[1])
    clearance = np.exp(rng.uniform(lo, hi, size=s))
    inside = rng.random(s) < cfg.inside_share
    clearance[inside] = -rng.uniform(0.0, 3.0, size=int(inside.sum()))
    rel = rng.uniform(-np.radians(100), np.radians(100), size=s)
    behind = rng.random(s) < cfg.behind_share
    rel[behind] = rng.uniform(np.radians(100), np.radians(260), size=int(behind.sum()))
    bearing = np.stack([np.cos(heading + rel), np.sin(heading + rel)], -1)
    want = r_tau + clearance  # distance from the nearest vehicle to the jammer (m)
    dist = want + np.abs(offsets).max(axis=(1, 2))
    for _ in range(6):  # nearest-vehicle distance moves ~1:1 with the centroid distance
        jam = bearing * dist[:, None]
        nearest = np.linalg.norm(offsets - jam[:, None, :], axis=-1).min(axis=1)
        dist = np.maximum(dist + (want - nearest), 0.5)
    return bearing * dist[:, None]


# ---------------------------------------------------------------- public generators


def sample_snapshots(n: int, seed: int, cfg: FlightConfig | None = None) -> SnapshotSet:
    """``n`` independent snapshots drawn with ``cfg`` (defaults: the paper's six-UAV triangle).

    Reproducible: the same (n, seed, cfg) gives the same arrays.
    """
    cfg = cfg or FlightConfig()
    rng = np.random.default_rng(seed)
    offsets, heading, vel = _formations(n, rng, cfg)
    r_tau = rng.uniform(*cfg.r_tau_m, size=n)
    A = np.asarray(strength_for_radius(r_tau, cfg.p_tau, cfg.k), dtype=float).reshape(n)
    jam_rel = _place_jammers(offsets, heading, r_tau, rng, cfg)
    centre = rng.uniform(-cfg.world_half_m, cfg.world_half_m, size=(n, 2))
    pos = centre[:, None, :] + offsets
    jam = centre + jam_rel
    kinds, packets = _noise_draw(n, rng, cfg)
    shade = np.exp(rng.normal(0.0, cfg.shadowing_log_std, size=pos.shape[:2])) if cfg.shadowing_log_std > 0 else 1.0
    p_true = np.clip(_p_of(pos, jam, A, cfg.k) * shade, P_EPS, 1.0 - P_EPS)
    p_then_true = np.clip(_p_of(pos - vel * cfg.rate_dt_s, jam, A, cfg.k) * shade, P_EPS, 1.0 - P_EPS)
    p = _measure(p_true, kinds, packets, rng, cfg.lognormal_sigma)
    p_then = _measure(p_then_true, kinds, packets, rng, cfg.lognormal_sigma)
    return SnapshotSet(
        positions=pos, velocities=vel, p=p, p_true=p_true,
        dpdt=rate_from_history(p, p_then, cfg.rate_dt_s),
        jammer=np.concatenate([jam, A[:, None]], axis=1), r_tau=r_tau,
        window_packets=packets, noise_kind=kinds,
        comm_range_m=cfg.comm_range_m, p_tau=cfg.p_tau, k=cfg.k,
    )


def _one_flight(rng: np.random.Generator, cfg: FlightConfig, dt_s: float) -> Flight:
    """A straight flight at constant speed from ~200 m before the jammer to 50 m past it."""
    offsets, heading, vel = _formations(1, rng, cfg)
    r_tau = float(rng.uniform(*cfg.r_tau_m))
    A = float(strength_for_radius(r_tau, cfg.p_tau, cfg.k))
    half_width = float(np.abs(offsets[0]).max())
    cross = (r_tau + half_width + float(np.exp(rng.uniform(np.log(2.0), np.log(40.0))))) * rng.choice([-1.0, 1.0])
    start = float(rng.uniform(150.0, 250.0))
    speed = float(np.linalg.norm(vel[0].mean(axis=0)))
    times = np.arange(0.0, (start + 50.0) / speed, dt_s)
    along = np.array([np.cos(heading[0]), np.sin(heading[0])])
    normal = np.array([-along[1], along[0]])
    centre0 = rng.uniform(-cfg.world_half_m, cfg.world_half_m, size=2)
    jam = centre0 + along * start + normal * cross
    centres = centre0 + times[:, None] * vel[0].mean(axis=0)  # (T, 2)
    pos = centres[:, None, :] + offsets[0][None]  # (T, N, 2)
    vels = np.repeat(vel, len(times), axis=0)
    kinds, packets = _noise_draw(1, rng, cfg)
    t_kind = np.repeat(kinds, len(times))
    t_packets = np.repeat(packets, len(times))
    jam_t = np.repeat(jam[None], len(times), axis=0)
    A_t = np.full(len(times), A)
    p = _measure(_p_of(pos, jam_t, A_t, cfg.k), t_kind, t_packets, rng, cfg.lognormal_sigma)
    p_then = _measure(_p_of(pos - vels * cfg.rate_dt_s, jam_t, A_t, cfg.k), t_kind, t_packets, rng, cfg.lognormal_sigma)
    dpdt = rate_from_history(p, p_then, cfg.rate_dt_s)
    wp = int(packets[0])
    snaps = [
        Snapshot(positions=pos[i], velocities=vels[i], p=p[i], dpdt=dpdt[i], comm_range_m=cfg.comm_range_m,
                 p_tau=cfg.p_tau, k=cfg.k, window_packets=wp if wp > 0 else None, t=float(times[i]))
        for i in range(len(times))
    ]
    return Flight(snapshots=snaps, jammer=np.array([jam[0], jam[1], A]), r_tau=r_tau,
                  distance_m=np.linalg.norm(centres - jam, axis=-1), noise_kind=str(kinds[0]),
                  window_packets=wp, dt_s=dt_s)


def sample_flights(n_flights: int, seed: int, cfg: FlightConfig | None = None, dt_s: float = 0.5) -> list[Flight]:
    """``n_flights`` straight flights past a jammer, snapshots every ``dt_s`` seconds (simulated).

    Each flight keeps one noise model throughout; the swarm passes outside the danger disc
    (2-40 m clearance at closest approach). Reproducible from ``seed``.
    """
    cfg = cfg or FlightConfig()
    if not dt_s > 0:
        raise ValueError("dt_s must be > 0")
    rng = np.random.default_rng(seed)
    return [_one_flight(rng, cfg, dt_s) for _ in range(n_flights)]


# The out-of-distribution sets of ``antijam eval`` (never used in training): name, changes to
# ``FlightConfig``. Training drew r_tau 8-40 m, swarms of 3-16 in triangles and grids 10-15 m
# apart, and no shadowing.
OOD_SETS: tuple[tuple[str, dict], ...] = (
    ("strong jammers (r_tau 40-80 m)", {"r_tau_m": (40.0, 80.0)}),
    ("8 in a line, 18-26 m apart", {"n_vehicles": 8, "formation": "line", "spacing_m": (18.0, 26.0)}),
    ("shadowing (ln P sd 0.3)", {"shadowing_log_std": 0.3}),
)


def with_vehicles(cfg: FlightConfig, n_vehicles: int, formation: str | None = None) -> FlightConfig:
    """``cfg`` for another swarm size (and formation)."""
    return replace(cfg, n_vehicles=n_vehicles, formation=formation or cfg.formation)
