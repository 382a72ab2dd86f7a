"""The point U-Net trunk shared by the segmentation network and the interaction prior.

Levels are prefixes of a farthest-point-sampled cloud (2048 → 512 → 128 → 32 points: every FPS
prefix is an FPS sample); each level aggregates its ``k`` nearest neighbours with an edge MLP and
max-pooling, and the decoder interpolates back with skip connections. Pure PyTorch: it trains on
two CPU cores.
"""

from __future__ import annotations

import torch
from torch import nn
from torch.nn import functional as F

LEVELS = (2048, 512, 128, 32)


def knn(query: torch.Tensor, ref: torch.Tensor, k: int) -> torch.Tensor:
    """B x Nq x k indices of the nearest ``ref`` points of each ``query`` point."""
    d = torch.cdist(query, ref)
    return d.topk(min(k, ref.shape[1]), dim=2, largest=False).indices


def gather(x: torch.Tensor, idx: torch.Tensor) -> torch.Tensor:
    """x: B x N x C, idx: B x M x k → B x M x k x C."""
    B, M, k = idx.shape
    flat = idx.reshape(B, M * k, 1).expand(-1, -1, x.shape[2])
    return torch.gather(x, 1, flat).reshape(B, M, k, x.shape[2])


class EdgeConv(nn.Module):
    """Max over neighbours of MLP([f_j - f_i, x_j - x_i]) plus a point-wise term."""

    def __init__(self, c_in: int, c_out: int) -> None:
        super().__init__()
        self.edge = nn.Sequential(nn.Linear(c_in + 3, c_out), nn.LayerNorm(c_out), nn.GELU(), nn.Linear(c_out, c_out))
        self.point = nn.Linear(c_in, c_out)
        self.norm = nn.LayerNorm(c_out)

    def forward(self, xyz_q, f_q, xyz_r, f_r, idx):
        nb_f = gather(f_r, idx) - f_q[:, :, None]
        nb_x = gather(xyz_r, idx) - xyz_q[:, :, None]
        e = self.edge(torch.cat([nb_f, nb_x], dim=3)).max(dim=2).values
        return F.gelu(self.norm(e + self.point(f_q)))


class UNetTrunk(nn.Module):
    """Per-point input features → per-point features of ``width`` channels (subclasses add heads)."""

    def __init__(self, c_in: int, width: int, k: int) -> None:
        super().__init__()
        self.k = k
        w = [width * 2**i for i in range(len(LEVELS))]
        self.stem = nn.Linear(c_in, w[0])
        self.enc = nn.ModuleList([EdgeConv(w[0], w[0])] + [EdgeConv(w[i - 1], w[i]) for i in range(1, len(LEVELS))])
        self.dec = nn.ModuleList([nn.Sequential(nn.Linear(w[i + 1] + w[i], w[i]), nn.LayerNorm(w[i]), nn.GELU())
                                  for i in range(len(LEVELS) - 1)])
        self.refine = EdgeConv(w[0], w[0])

    def trunk(self, x: torch.Tensor, f: torch.Tensor) -> torch.Tensor:
        """x: B x N x 3 normalised coordinates (FPS order), f: B x N x c_in → B x N x width."""
        n = [min(lv, x.shape[1]) for lv in LEVELS]
        feats = [self.stem(f)]
        idx0 = knn(x, x, self.k)
        feats[0] = self.enc[0](x, feats[0], x, feats[0], idx0)
        for i in range(1, len(n)):
            q = x[:, : n[i]]
            idx = knn(q, x[:, : n[i - 1]], self.k)
            feats.append(self.enc[i](q, feats[i - 1][:, : n[i]], x[:, : n[i - 1]], feats[i - 1], idx))
        up = feats[-1]
        for i in range(len(n) - 2, -1, -1):
            q, r = x[:, : n[i]], x[:, : n[i + 1]]
            dist, idx = torch.cdist(q, r).topk(min(3, r.shape[1]), dim=2, largest=False)
            wgt = 1.0 / (dist + 1e-4)
            wgt = wgt / wgt.sum(dim=2, keepdim=True)
            interp = (gather(up, idx) * wgt[..., None]).sum(dim=2)
            up = self.dec[i](torch.cat([interp, feats[i]], dim=2))
        return self.refine(x, up, x, up, idx0)
