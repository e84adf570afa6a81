"""Sum voxel pooling (BEVHeight's CUDA op, in plain PyTorch).

Cell index = truncation toward zero of (P - lower) / size, with
lower = (b0 + size/2) - size/2 computed in float32 as BEVHeight does; so a
point up to one cell below a lower bound still lands in cell 0. Points whose
integer index falls outside [0, n) on any axis are dropped. Every kept
point's feature is added to its (y, x) cell; the z index only filters.
"""

from __future__ import annotations

import torch


def grid_params(cfg: dict, dtype: torch.dtype = torch.float32):
    """(lower, size, num); lower and size in `dtype` (float32 is BEVHeight's and the engine's)."""
    b = [cfg["voxel"][k] for k in ("x", "y", "z")]
    size = torch.tensor([r[2] for r in b], dtype=dtype)
    coord = torch.tensor([r[0] + r[2] / 2.0 for r in b], dtype=dtype)
    num = [int((r[1] - r[0]) / r[2]) for r in b]
    return coord - size / 2.0, size, num


def cell_indices(geom: torch.Tensor, lower: torch.Tensor, size: torch.Tensor) -> torch.Tensor:
    return ((geom - lower.to(geom.device)) / size.to(geom.device)).to(torch.int64)  # trunc


def voxel_pool(geom: torch.Tensor, feats: torch.Tensor, lower, size, num) -> torch.Tensor:
    """geom (B, D, h, w, 3); feats (B, D, h, w, C) -> (B, C, Y, X)."""
    B, C = feats.shape[0], feats.shape[-1]
    nx, ny, nz = num
    idx = cell_indices(geom, lower, size).reshape(B, -1, 3)
    x, y, z = idx[..., 0], idx[..., 1], idx[..., 2]
    keep = (x >= 0) & (x < nx) & (y >= 0) & (y < ny) & (z >= 0) & (z < nz)
    batch = torch.arange(B, device=geom.device).view(B, 1)
    flat = batch * (ny * nx) + y * nx + x
    trash = B * ny * nx  # dropped points go to one extra cell, cut off afterwards
    flat = torch.where(keep, flat, torch.full_like(flat, trash)).reshape(-1, 1)
    out = torch.zeros(trash + 1, C, dtype=feats.dtype, device=feats.device)
    out = out.scatter_add(0, flat.expand(-1, C), feats.reshape(-1, C))
    return out[:trash].view(B, ny, nx, C).permute(0, 3, 1, 2).contiguous()
