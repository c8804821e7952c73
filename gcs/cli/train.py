"""``antijam train``: generate the data set, train the GCN, write weights, metadata and loss curves.

Writes into ``--out``: ``gcn.pt`` and ``gcn.json`` (load them with
``GcnEstimator.load(DIR)``; copy them into ``models/weights/`` to ship them),
``loss.png`` (the paper's Fig. 4) and ``metrics.json`` (validation accuracy by band).
"""
from __future__ import annotations

import argparse
import json
import subprocess
import sys
import time
from pathlib import Path

from gcs.cli import CliError

QUICK = {"samples": 4000, "epochs": 4}  # under a minute: for tests and smoke runs


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--samples", type=int, default=None, help="snapshots to generate, train + validation (default 100000)")
    parser.add_argument("--epochs", type=int, default=None, help="training epochs (default 20)")
    parser.add_argument("--out", type=Path, default=Path("antijam-train"), help="output folder (default ./antijam-train)")
    parser.add_argument("--seed", type=int, default=0, help="seed of the data set and the initial weights")
    parser.add_argument("--quick", action="store_true", help=f"small preset for tests, under a minute ({QUICK})")
    parser.add_argument("--time-limit-min", type=float, default=28.0, help="stop after the epoch that would cross this (min)")
    parser.add_argument("--batch-size", type=int, default=32, help="batch size (paper: 32)")
    parser.add_argument("--lr", type=float, default=1e-3, help="learning rate (paper: 0.001)")
    parser.add_argument("--layers", type=int, default=2, help="graph-convolution layers (paper: 2)")
    parser.add_argument("--hidden", type=int, default=64, help="hidden width")
    parser.add_argument("--threads", type=int, default=None, help="torch threads, 1 or 2 (default 1: tiny batches gain nothing from a second thread on a busy machine)")


class _Bar:
    """A one-line progress bar on stderr, redrawn with a carriage return."""

    def __init__(self, width: int = 30) -> None:
        self.width, self.started, self.last = width, time.monotonic(), 0.0

    def __call__(self, frac: float, text: str) -> None:
        now = time.monotonic()
        if now - self.last < 0.2 and frac < 1.0:
            return
        self.last = now
        done = int(self.width * min(max(frac, 0.0), 1.0))
        spent = now - self.started
        eta = spent * (1 - frac) / frac if frac > 0 else 0.0
        sys.stderr.write(f"\r[{'#' * done}{'.' * (self.width - done)}] {frac * 100:5.1f}% {text}  {spent:5.0f}s eta {eta:4.0f}s ")
        sys.stderr.flush()

    def close(self) -> None:
        sys.stderr.write("\n")


def _git_commit() -> str:
    root = Path(__file__).resolve().parents[2]
    try:
        head = subprocess.run(["git", "rev-parse", "HEAD"], cwd=root, capture_output=True, text=True, timeout=10)
        dirty = subprocess.run(["git", "status", "--porcelain", "--", "models", "gcs/cli/train.py"], cwd=root,
                               capture_output=True, text=True, timeout=10)
        commit = head.stdout.strip() or "unknown"
        return commit + ("-dirty" if dirty.stdout.strip() else "")
    except (OSError, subprocess.SubprocessError):
        return "unknown"


def plot_losses(history: dict[str, list[float]], path: Path) -> None:
    """The paper's Fig. 4: training and validation loss per epoch."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(6, 4), dpi=110)
    epochs = range(1, len(history["train"]) + 1)
    ax.plot(epochs, history["train"], label="training")
    ax.plot(epochs, history["val"], label="validation")
    ax.set_xlabel("epoch")
    ax.set_ylabel("loss (Gaussian NLL, position + ln r_tau)")
    ax.set_title("GCN jammer estimator: training and validation loss")
    ax.grid(alpha=0.3)
    ax.legend()
    fig.tight_layout()
    fig.savefig(path)
    plt.close(fig)


def _config(args: argparse.Namespace):  # -> tuple[TrainConfig, GcnConfig]
    from models.estimator.gcn import GcnConfig
    from models.lab.training import TrainConfig

    samples = args.samples if args.samples is not None else (QUICK["samples"] if args.quick else 100_000)
    epochs = args.epochs if args.epochs is not None else (QUICK["epochs"] if args.quick else TrainConfig.epochs)
    for name, value in (("--samples", samples), ("--epochs", epochs), ("--batch-size", args.batch_size),
                        ("--layers", args.layers), ("--hidden", args.hidden)):
        if value < 1:
            raise CliError(f"{name} must be >= 1, got {value}")
    if samples < 100:
        raise CliError(f"--samples must be >= 100, got {samples}")
    if args.threads is not None and args.threads not in (1, 2):
        raise CliError(f"--threads must be 1 or 2 (a 2-core machine), got {args.threads}")
    if not args.lr > 0:
        raise CliError(f"--lr must be > 0, got {args.lr}")
    cfg = TrainConfig(samples=samples, epochs=epochs, seed=args.seed, batch_size=args.batch_size, lr=args.lr,
                      time_limit_s=args.time_limit_min * 60.0 if args.time_limit_min > 0 else None,
                      threads=args.threads or 1)
    return cfg, GcnConfig(layers=args.layers, hidden=args.hidden)


def run(args: argparse.Namespace) -> int:
    cfg, model_cfg = _config(args)
    try:
        args.out.mkdir(parents=True, exist_ok=True)
    except OSError as e:
        raise CliError(f"--out {args.out}: cannot create folder ({e.strerror})") from e
    from models.estimator.gcn_estimator import save_weights
    from models.lab.training import train

    bar = _Bar()
    result = train(cfg, model_cfg, progress=bar)
    bar.close()
    meta = {
        "git_commit": _git_commit(), "trained_at_unix_s": int(time.time()), "elapsed_s": round(result.elapsed_s, 1),
        "train_config": cfg.to_dict(), "epochs_run": len(result.history["train"]),
        "untrained_val_loss": result.untrained_val_loss, "final_val_loss": min(result.history["val"]),
        "calibration": result.calibration, "history": result.history,
    }
    save_weights(args.out, result.model, meta)
    plot_losses(result.history, args.out / "loss.png")
    (args.out / "metrics.json").write_text(json.dumps(result.metrics, indent=2) + "\n", encoding="utf-8")
    print(f"untrained validation loss {result.untrained_val_loss:.3f} -> trained {min(result.history['val']):.3f} "
          f"after {len(result.history['train'])} epochs in {result.elapsed_s:.0f} s")
    for band in ("all >100", "all 60-100", "all 30-60", "all <30"):
        m = result.metrics.get(band)
        if m:
            print(f"  {band[4:]:>7} m: median position error {m['pos_median_m']:6.1f} m, r_tau {m['r_tau_median_m']:5.1f} m, "
                  f"90% coverage {m['coverage90_pos']:.2f} (n={m['n']})")
    print(f"wrote {args.out}/gcn.pt, gcn.json, loss.png, metrics.json")
    return 0
