"""The jammer GCN (paper, Section III) in torch: I/O-free, configured by a dataclass.

Shapes: B graphs, N nodes (padded; ``mask`` marks real ones), F node features,
G global features, H hidden width. Every layer is dense and batched, so any N runs.

    nodes (B, N, F) --encoder--> (B, N, H)
      --GraphConv x layers: relu(Â h W) (+ h if residual)--> (B, N, H)
      --readout: masked mean (+ max)--> (B, H or 2H) (+ globals (B, G))
      --MLP head--> (B, 7): jammer x, y (frame units), Cholesky (log l11, l21, log l22)
                            of its covariance, ln(r_tau / R_REF_M), log variance of that

with Â = D^-1/2 (A + I) D^-1/2 (Kipf & Welling). The strength is carried as the danger
radius r_tau = R_REF_M * exp(.) > 0, so A = (P_tau / k) ** (1 / r_tau) stays in (0, 1).
"""
from __future__ import annotations

import math
from dataclasses import asdict, dataclass

import torch
from torch import Tensor, nn

R_REF_M = 20.0  # r_tau is predicted as ln(r_tau / R_REF_M)
LOG_STD_RANGE = (-6.0, 4.0)  # clamp of log Cholesky diagonals (frame units)
LOG_R_RANGE = (-4.0, 4.0)
LOG_VAR_RANGE = (-10.0, 6.0)
OUTPUTS = 7


@dataclass
class GcnConfig:
    """Constructor arguments, stored with the weights so the model can be rebuilt."""

    node_features: int = 9  # F, features.NODE_FEATURES
    global_features: int = 8  # G, features.GLOBAL_FEATURES
    hidden: int = 64  # H
    layers: int = 2  # graph convolutions (paper: 2)
    residual: bool = True  # h + relu(Â h W) instead of relu(Â h W)
    encoder: bool = True  # a per-node MLP before the graph convolutions
    readout: str = "meanmax"  # "mean" or "meanmax"
    use_globals: bool = True  # feed the swarm-level features to the head
    head_hidden: int = 128

    def to_dict(self) -> dict:
        return asdict(self)


def normalized_adjacency(adj: Tensor, mask: Tensor) -> Tensor:
    """Â = D^-1/2 (A + I) D^-1/2 on real nodes: adj (B, N, N) 0/1, mask (B, N) bool."""
    m = mask.to(adj.dtype)
    a = adj * m[:, :, None] * m[:, None, :] + torch.diag_embed(m)  # self-loops on real nodes
    deg = a.sum(-1).clamp(min=1.0)  # (B, N)
    inv = deg.rsqrt()
    return inv[:, :, None] * a * inv[:, None, :]


class GraphConv(nn.Module):
    """One graph convolution: relu(Â h W + b), optionally residual."""

    def __init__(self, width: int, residual: bool) -> None:
        super().__init__()
        self.lin = nn.Linear(width, width)
        self.residual = residual

    def forward(self, h: Tensor, a_hat: Tensor) -> Tensor:
        out = torch.relu(a_hat @ self.lin(h))  # (B, N, H)
        return h + out if self.residual else out


class JammerGcn(nn.Module):
    """Swarm graph -> one jammer's position, danger radius and their uncertainty."""

    def __init__(self, cfg: GcnConfig) -> None:
        super().__init__()
        self.cfg = cfg
        h = cfg.hidden
        if cfg.encoder:
            self.encode: nn.Module = nn.Sequential(nn.Linear(cfg.node_features, h), nn.ReLU(), nn.Linear(h, h))
        else:
            self.encode = nn.Linear(cfg.node_features, h)
        self.convs = nn.ModuleList(GraphConv(h, cfg.residual) for _ in range(cfg.layers))
        read = h * (2 if cfg.readout == "meanmax" else 1) + (cfg.global_features if cfg.use_globals else 0)
        self.head = nn.Sequential(
            nn.Linear(read, cfg.head_hidden), nn.ReLU(),
            nn.Linear(cfg.head_hidden, cfg.head_hidden), nn.ReLU(),
            nn.Linear(cfg.head_hidden, OUTPUTS),
        )

    def forward(self, nodes: Tensor, adj: Tensor, mask: Tensor, globals_: Tensor) -> Tensor:
        """nodes (B, N, F), adj (B, N, N), mask (B, N) bool, globals_ (B, G) -> raw (B, 7)."""
        a_hat = normalized_adjacency(adj, mask)
        m = mask.to(nodes.dtype)[..., None]  # (B, N, 1)
        h = self.encode(nodes) * m
        for conv in self.convs:
            h = conv(h, a_hat) * m
        count = m.sum(1).clamp(min=1.0)  # (B, 1)
        parts = [h.sum(1) / count]  # (B, H) mean
        if self.cfg.readout == "meanmax":
            parts.append(h.masked_fill(m == 0, -1e4).amax(1))  # (B, H) max
        if self.cfg.use_globals:
            parts.append(globals_)
        return self.head(torch.cat(parts, -1))


@dataclass
class Prediction:
    """Named outputs, frame units: mean (B, 2), scale_tril (B, 2, 2), log_r (B,), log_r_var (B,)."""

    mean: Tensor
    scale_tril: Tensor
    log_r: Tensor
    log_r_var: Tensor

    @property
    def cov(self) -> Tensor:
        """(B, 2, 2) position covariance, frame units squared."""
        return self.scale_tril @ self.scale_tril.transpose(-1, -2)

    @property
    def r_tau_m(self) -> Tensor:
        return R_REF_M * torch.exp(self.log_r)


def split(raw: Tensor) -> Prediction:
    """Raw head output (B, 7) into the named, constrained outputs."""
    l11 = torch.exp(raw[:, 2].clamp(*LOG_STD_RANGE))
    l22 = torch.exp(raw[:, 4].clamp(*LOG_STD_RANGE))
    zero = torch.zeros_like(l11)
    tril = torch.stack([torch.stack([l11, zero], -1), torch.stack([raw[:, 3], l22], -1)], -2)
    return Prediction(
        mean=raw[:, :2], scale_tril=tril,
        log_r=raw[:, 5].clamp(*LOG_R_RANGE), log_r_var=raw[:, 6].clamp(*LOG_VAR_RANGE),
    )


def nll(pred: Prediction, target_xy: Tensor, target_log_r: Tensor) -> tuple[Tensor, Tensor]:
    """Gaussian negative log-likelihoods per graph: position (B,) and ln r_tau (B,).

    Position: 0.5 |L^-1 (y - mu)|^2 + log det L (+ log 2 pi); r: 0.5 (e^2 / var + log var).
    """
    d = target_xy - pred.mean  # (B, 2)
    l = pred.scale_tril
    z1 = d[:, 0] / l[:, 0, 0]
    z2 = (d[:, 1] - l[:, 1, 0] * z1) / l[:, 1, 1]
    pos = 0.5 * (z1**2 + z2**2) + torch.log(l[:, 0, 0]) + torch.log(l[:, 1, 1]) + math.log(2 * math.pi)
    e = target_log_r - pred.log_r
    r = 0.5 * (e**2 * torch.exp(-pred.log_r_var) + pred.log_r_var + math.log(2 * math.pi))
    return pos, r
