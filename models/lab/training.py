"""Training the jammer GCN on the simulated data set; calibration; accuracy by distance band.

No files here: ``train`` returns the model, its loss curves, calibration and metrics, and
reports progress through a callback; ``antijam train`` (gcs/cli/train.py) writes
the weights, the metadata and the loss-curve PNG.
"""
from __future__ import annotations

import math
import time
from dataclasses import asdict, dataclass, field
from typing import Callable

import numpy as np
import torch
from numpy.typing import NDArray

from models.lab.dataset import FlightConfig, SnapshotSet, sample_snapshots, with_vehicles
from models.estimator.features import LENGTH_SCALE_M, build_features
from models.estimator.gcn import R_REF_M, GcnConfig, JammerGcn, nll, split

CHI2_2DOF_90 = 4.605170185988091  # 90% quantile of chi-square with 2 dof: the 2-D 90% ellipse
NORMAL_90 = 1.6448536269514722  # two-sided 90% of a standard normal
BANDS_M: tuple[tuple[str, float, float], ...] = (
    (">100", 100.0, math.inf), ("60-100", 60.0, 100.0), ("30-60", 30.0, 60.0), ("<30", 0.0, 30.0),
)
# Other swarm sizes mixed into training so any N works: (N, formation).
OTHER_SWARMS: tuple[tuple[int, str], ...] = ((3, "triangle"), (4, "grid"), (10, "triangle"), (16, "grid"))

Progress = Callable[[float, str], None]  # (fraction done 0..1, status text)


@dataclass
class TrainConfig:
    """Training settings; the paper's hyper-parameters are the defaults (batch 32, lr 1e-3)."""

    samples: int = 100_000  # snapshots generated in all (train + validation)
    val_share: float = 0.1  # share held out for validation and calibration
    other_n_share: float = 0.2  # share of samples from OTHER_SWARMS (the rest: 6 in a triangle)
    epochs: int = 20  # the paper's 1000 are not needed: the validation loss is flat long before
    batch_size: int = 32
    lr: float = 1e-3
    lr_final_share: float = 0.05  # cosine decay of the learning rate to this share of lr
    seed: int = 0
    time_limit_s: float | None = None  # stop after the epoch that would cross this (s)
    threads: int = 1  # torch.set_num_threads (2 at most; 1 is faster on a shared machine)

    def to_dict(self) -> dict:
        return asdict(self)


@dataclass
class Tensors:
    """A SnapshotSet as model inputs and targets (one N)."""

    nodes: torch.Tensor  # (S, N, F)
    adj: torch.Tensor  # (S, N, N)
    mask: torch.Tensor  # (S, N)
    globals_: torch.Tensor  # (S, G)
    target_xy: torch.Tensor  # (S, 2) frame units
    target_log_r: torch.Tensor  # (S,)
    distance_m: NDArray[np.float64]  # (S,)
    noise: NDArray[np.str_]  # (S,) "window20", "window100", "lognormal", ...

    def __len__(self) -> int:
        return int(self.nodes.shape[0])


@dataclass
class TrainResult:
    model: JammerGcn
    model_config: GcnConfig
    train_config: TrainConfig
    history: dict[str, list[float]]  # "train", "val": mean loss per epoch
    untrained_val_loss: float
    calibration: dict[str, float]
    metrics: dict = field(default_factory=dict)
    elapsed_s: float = 0.0


def noise_labels(s: SnapshotSet) -> NDArray[np.str_]:
    """Per-sample noise label: "window20", "window100", "lognormal", "exact"."""
    return np.array([f"{k}{n}" if n > 0 else str(k) for k, n in zip(s.noise_kind, s.window_packets)])


def to_tensors(s: SnapshotSet) -> Tensors:
    """Features and frame-relative targets of every sample of ``s``."""
    g = build_features(s.positions, s.velocities, s.p, s.dpdt, s.window_packets, s.comm_range_m)
    xy = g.frame.to_frame(s.jammer[:, :2])
    return Tensors(
        nodes=torch.from_numpy(g.nodes), adj=torch.from_numpy(g.adjacency), mask=torch.from_numpy(g.mask),
        globals_=torch.from_numpy(g.globals), target_xy=torch.from_numpy(xy.astype(np.float32)),
        target_log_r=torch.from_numpy(np.log(s.r_tau / R_REF_M).astype(np.float32)),
        distance_m=s.distance_m, noise=noise_labels(s),
    )


def make_sets(cfg: TrainConfig) -> tuple[list[Tensors], list[Tensors]]:
    """Train and validation tensors per swarm size, generated from ``cfg.seed``."""
    base = FlightConfig()
    n_other = int(cfg.samples * cfg.other_n_share) // len(OTHER_SWARMS)
    plan = [(base, cfg.samples - n_other * len(OTHER_SWARMS))]
    plan += [(with_vehicles(base, n, f), n_other) for n, f in OTHER_SWARMS]
    train, val = [], []
    for i, (fc, count) in enumerate(plan):
        if count < 2:
            continue
        s = sample_snapshots(count, seed=cfg.seed * 1000 + i, cfg=fc)
        n_val = max(1, int(round(count * cfg.val_share)))
        val.append(to_tensors(s.subset(slice(0, n_val))))
        train.append(to_tensors(s.subset(slice(n_val, None))))
    return train, val


def _loss(model: JammerGcn, t: Tensors, idx: torch.Tensor | slice) -> torch.Tensor:
    pred = split(model(t.nodes[idx], t.adj[idx], t.mask[idx], t.globals_[idx]))
    pos, r = nll(pred, t.target_xy[idx], t.target_log_r[idx])
    return pos + r  # (B,)


@torch.no_grad()
def mean_loss(model: JammerGcn, sets: list[Tensors], chunk: int = 4096) -> float:
    """Mean per-sample loss over all ``sets``."""
    model.eval()
    total, count = 0.0, 0
    for t in sets:
        for i in range(0, len(t), chunk):
            total += float(_loss(model, t, slice(i, i + chunk)).sum())
            count += min(chunk, len(t) - i)
    return total / max(count, 1)


def _batches(sets: list[Tensors], batch: int, gen: torch.Generator) -> list[tuple[int, torch.Tensor]]:
    """Every training sample once, in batches of one swarm size, in random order."""
    out = []
    for k, t in enumerate(sets):
        perm = torch.randperm(len(t), generator=gen)
        out += [(k, perm[i:i + batch]) for i in range(0, len(t), batch)]
    order = torch.randperm(len(out), generator=gen).tolist()
    return [out[i] for i in order]


def _epoch(model: JammerGcn, opt: torch.optim.Optimizer, sched: torch.optim.lr_scheduler.LRScheduler,
           sets: list[Tensors], cfg: TrainConfig, gen: torch.Generator, tick: Callable[[float, float], None]) -> float:
    model.train()
    batches = _batches(sets, cfg.batch_size, gen)
    total, count = 0.0, 0
    for j, (k, idx) in enumerate(batches):
        loss = _loss(model, sets[k], idx).mean()
        opt.zero_grad(set_to_none=True)
        loss.backward()
        torch.nn.utils.clip_grad_norm_(model.parameters(), 5.0)
        opt.step()
        sched.step()
        total, count = total + loss.item() * len(idx), count + len(idx)
        if j % 50 == 0:
            tick((j + 1) / len(batches), total / count)
    return total / max(count, 1)


def train(cfg: TrainConfig, model_cfg: GcnConfig | None = None, progress: Progress | None = None,
          sets: tuple[list[Tensors], list[Tensors]] | None = None) -> TrainResult:
    """Train a GCN from scratch; keep the weights with the best validation loss; calibrate.

    ``sets`` (train, validation) replaces the generated data set (ablations reuse one).
    """
    torch.set_num_threads(max(1, min(cfg.threads, 2)))
    torch.manual_seed(cfg.seed)
    model_cfg = model_cfg or GcnConfig()
    started = time.perf_counter()
    train_sets, val_sets = sets if sets is not None else make_sets(cfg)
    model = JammerGcn(model_cfg)
    untrained = mean_loss(model, val_sets)
    opt = torch.optim.Adam(model.parameters(), lr=cfg.lr)
    steps = cfg.epochs * sum(math.ceil(len(t) / cfg.batch_size) for t in train_sets)
    sched = torch.optim.lr_scheduler.CosineAnnealingLR(opt, T_max=max(steps, 1), eta_min=cfg.lr * cfg.lr_final_share)
    gen = torch.Generator().manual_seed(cfg.seed)
    history: dict[str, list[float]] = {"train": [], "val": []}
    best, best_state = math.inf, {k: v.clone() for k, v in model.state_dict().items()}
    for epoch in range(cfg.epochs):
        t0 = time.perf_counter()

        def tick(frac: float, loss: float, e: int = epoch) -> None:
            if progress:
                progress((e + frac) / cfg.epochs, f"epoch {e + 1}/{cfg.epochs} loss {loss:.3f}")

        history["train"].append(_epoch(model, opt, sched, train_sets, cfg, gen, tick))
        history["val"].append(mean_loss(model, val_sets))
        if history["val"][-1] < best:
            best, best_state = history["val"][-1], {k: v.clone() for k, v in model.state_dict().items()}
        if progress:
            progress((epoch + 1) / cfg.epochs, f"epoch {epoch + 1}/{cfg.epochs} train {history['train'][-1]:.3f} val {history['val'][-1]:.3f}")
        spent, per_epoch = time.perf_counter() - started, time.perf_counter() - t0
        if cfg.time_limit_s is not None and spent + per_epoch > cfg.time_limit_s:
            break
    model.load_state_dict(best_state)
    calib = calibrate(model, val_sets)
    result = TrainResult(model, model_cfg, cfg, history, untrained, calib)
    result.metrics = evaluate(model, val_sets, calib)
    result.elapsed_s = time.perf_counter() - started
    return result


@torch.no_grad()
def _errors(model: JammerGcn, t: Tensors) -> dict[str, NDArray]:
    """Per-sample position error (m), r_tau error (m), Mahalanobis d^2, r z-score."""
    model.eval()
    pred = split(model(t.nodes, t.adj, t.mask, t.globals_))
    d = (t.target_xy - pred.mean).double()
    cov = pred.cov.double()
    d2 = torch.einsum("bi,bij,bj->b", d, torch.linalg.inv(cov), d)
    zr = (t.target_log_r - pred.log_r) / torch.exp(0.5 * pred.log_r_var)
    r_true = R_REF_M * torch.exp(t.target_log_r)
    return {
        "pos_m": (d.norm(dim=-1) * LENGTH_SCALE_M).numpy(), "d2": d2.numpy(), "zr": zr.abs().numpy(),
        "r_m": (pred.r_tau_m - r_true).abs().numpy(), "dist": t.distance_m, "noise": t.noise,
    }


def _all_errors(model: JammerGcn, sets: list[Tensors]) -> dict[str, NDArray]:
    parts = [_errors(model, t) for t in sets]
    return {k: np.concatenate([p[k] for p in parts]) for k in parts[0]}


def calibrate(model: JammerGcn, val_sets: list[Tensors]) -> dict[str, float]:
    """Scale factors so the stated 90% regions hold the truth 90% of the time on validation.

    ``pos_cov_scale`` multiplies the position covariance, ``r_var_scale`` the ln r_tau variance.
    """
    e = _all_errors(model, val_sets)
    pos = float(np.quantile(e["d2"], 0.9) / CHI2_2DOF_90)
    r = float((np.quantile(e["zr"], 0.9) / NORMAL_90) ** 2)
    return {"pos_cov_scale": pos, "r_var_scale": r}


def evaluate(model: JammerGcn, sets: list[Tensors], calib: dict[str, float]) -> dict:
    """Median/90th-percentile errors and 90% coverage by distance band and noise model."""
    e = _all_errors(model, sets)
    inside_pos = e["d2"] / calib["pos_cov_scale"] <= CHI2_2DOF_90
    inside_r = e["zr"] / math.sqrt(calib["r_var_scale"]) <= NORMAL_90
    out: dict = {}
    for noise in ["all", *sorted(set(e["noise"].tolist()))]:
        sel_n = np.ones_like(inside_pos) if noise == "all" else e["noise"] == noise
        for name, lo, hi in BANDS_M:
            m = sel_n & (e["dist"] >= lo) & (e["dist"] < hi)
            if not m.any():
                continue
            out[f"{noise} {name}"] = {
                "n": int(m.sum()), "pos_median_m": float(np.median(e["pos_m"][m])),
                "pos_p90_m": float(np.quantile(e["pos_m"][m], 0.9)), "r_tau_median_m": float(np.median(e["r_m"][m])),
                "coverage90_pos": float(inside_pos[m].mean()), "coverage90_r": float(inside_r[m].mean()),
            }
    return out
