"""DMSC: deformable multi-scale spatial cross-attention of context over height features.

One Deformable-DETR encoder layer (post-norm) whose queries are the context
map (+ 2D sine encoding) and whose values are L levels built from the height
feature: a 1x1 projection to C_ctx at stride 16, then 2x2/2 average pools.

    q = ctx + pos                       reference = own pixel centre, normalised
    a = MSDeformAttn(q, ref, values)
    x = LN1(ctx + a);  out = LN2(x + FFN(x))        (replaces ctx before the lift)
"""

from __future__ import annotations

import math

import torch
import torch.nn.functional as F
from torch import nn

from .layers import act, tag


def sine_position_encoding(
    channels: int, h: int, w: int, temperature: float = 10000.0, device=None, dtype: torch.dtype = torch.float32
) -> torch.Tensor:
    """DETR sine encoding, normalised, Deformable-DETR's -0.5 offset: (channels, h, w).

    First channels/2 encode y, the rest x; within each half channel 2k is
    sin(p / T^(2k/(channels/2))) and 2k+1 the matching cos, with
    p = (i + 0.5) / (n + 1e-6) * 2*pi for row/column i of n.
    """
    nf = channels // 2
    scale = 2 * math.pi
    y = (torch.arange(h, dtype=dtype, device=device) + 0.5) / (h + 1e-6) * scale
    x = (torch.arange(w, dtype=dtype, device=device) + 0.5) / (w + 1e-6) * scale
    k = torch.arange(nf, dtype=dtype, device=device)
    dim_t = temperature ** (2 * torch.div(k, 2, rounding_mode="floor") / nf)
    py = y[:, None] / dim_t  # (h, nf)
    px = x[:, None] / dim_t
    py = torch.stack((py[:, 0::2].sin(), py[:, 1::2].cos()), dim=2).flatten(1)
    px = torch.stack((px[:, 0::2].sin(), px[:, 1::2].cos()), dim=2).flatten(1)
    pos_y = py[:, None, :].expand(h, w, nf)
    pos_x = px[None, :, :].expand(h, w, nf)
    return torch.cat((pos_y, pos_x), dim=2).permute(2, 0, 1).contiguous()


def ms_deform_sample(values: list[torch.Tensor], loc: torch.Tensor, weights: torch.Tensor) -> torch.Tensor:
    """Deformable-DETR core.

    values: per level (B, M, Dh, H_l, W_l); loc: (B, Q, M, L, P, 2) normalised (x, y);
    weights: (B, Q, M, L, P). Bilinear, zero outside, align_corners=False
    (pixel = loc * size - 0.5). Returns (B, Q, M * Dh).
    """
    B, Q, M, L, P, _ = loc.shape
    grid = 2 * loc - 1
    out = 0
    for lvl, v in enumerate(values):
        Dh, H, W = v.shape[2:]
        g = grid[:, :, :, lvl].permute(0, 2, 1, 3, 4).reshape(B * M, Q, P, 2)
        s = F.grid_sample(
            v.reshape(B * M, Dh, H, W), g, mode="bilinear", padding_mode="zeros", align_corners=False
        )  # (B*M, Dh, Q, P)
        wl = weights[:, :, :, lvl].permute(0, 2, 1, 3).reshape(B * M, 1, Q, P)
        out = out + (s * wl).sum(-1)
    return out.reshape(B, M * values[0].shape[2], Q).transpose(1, 2)


class MSDeformAttn(nn.Module):
    def __init__(self, channels: int, levels: int, heads: int, points: int):
        super().__init__()
        self.c, self.l, self.m, self.p = channels, levels, heads, points
        self.sampling_offsets = tag(nn.Linear(channels, heads * levels * points * 2), "none")
        self.attention_weights = tag(nn.Linear(channels, heads * levels * points), "none")
        self.value_proj = tag(nn.Linear(channels, channels), "none")
        self.output_proj = tag(nn.Linear(channels, channels), "none")
        self._reset()

    def _reset(self):
        # Deformable-DETR's start: head m looks along direction 2*pi*m/M, point p at radius p+1.
        nn.init.zeros_(self.sampling_offsets.weight)
        theta = torch.arange(self.m, dtype=torch.float32) * (2 * math.pi / self.m)
        g = torch.stack([theta.cos(), theta.sin()], -1)
        g = (g / g.abs().max(-1, keepdim=True)[0]).view(self.m, 1, 1, 2).repeat(1, self.l, self.p, 1)
        g *= torch.arange(1, self.p + 1, dtype=torch.float32).view(1, 1, -1, 1)
        with torch.no_grad():
            self.sampling_offsets.bias.copy_(g.flatten())
        nn.init.zeros_(self.attention_weights.weight)
        nn.init.zeros_(self.attention_weights.bias)
        nn.init.xavier_uniform_(self.value_proj.weight)
        nn.init.zeros_(self.value_proj.bias)
        nn.init.xavier_uniform_(self.output_proj.weight)
        nn.init.zeros_(self.output_proj.bias)

    def forward(self, query, reference, values):
        """query (B, Q, C); reference (Q, 2) normalised (x, y); values: per level (B, C, H_l, W_l)."""
        B, Q, _ = query.shape
        m, dh = self.m, self.c // self.m
        vs = []
        for v in values:
            H, W = v.shape[2:]
            v = act(self.value_proj, self.value_proj(v.flatten(2).transpose(1, 2)))  # (B, HW, C)
            vs.append(v.transpose(1, 2).reshape(B, m, dh, H, W))
        off = act(self.sampling_offsets, self.sampling_offsets(query)).view(B, Q, m, self.l, self.p, 2)
        w = act(self.attention_weights, self.attention_weights(query))
        w = w.view(B, Q, m, self.l * self.p).softmax(-1)
        w = w.view(B, Q, m, self.l, self.p)
        norm = torch.tensor(
            [[v.shape[-1], v.shape[-2]] for v in values], dtype=query.dtype, device=query.device
        )  # (L, 2) as (W, H)
        loc = reference.view(1, Q, 1, 1, 1, 2) + off / norm.view(1, 1, 1, self.l, 1, 2)
        return act(self.output_proj, self.output_proj(ms_deform_sample(vs, loc, w)))


class DMSC(nn.Module):
    def __init__(self, cfg: dict):
        super().__init__()
        d = cfg["dmsc"]
        c = cfg["height_net"]["context_channels"]
        self.levels = d["levels"]
        self.temperature = d["pos_temperature"]
        self.value_input_proj = tag(nn.Conv2d(cfg["height_net"]["mid_channels"], c, 1), "none")
        self.attn = MSDeformAttn(c, d["levels"], d["heads"], d["points"])
        self.norm1 = nn.LayerNorm(c)
        self.linear1 = tag(nn.Linear(c, d["ffn_channels"]), "relu")
        self.linear2 = tag(nn.Linear(d["ffn_channels"], c), "none")
        self.norm2 = nn.LayerNorm(c)

    def value_levels(self, height_feat):
        v = [act(self.value_input_proj, self.value_input_proj(height_feat))]
        for _ in range(1, self.levels):
            v.append(F.avg_pool2d(v[-1], 2, 2))
        return v

    def forward(self, context, height_feat):
        B, C, h, w = context.shape
        pos = sine_position_encoding(C, h, w, self.temperature, context.device, context.dtype)
        src = context.flatten(2).transpose(1, 2)  # (B, hw, C)
        query = src + pos.flatten(1).t()[None]
        ys = (torch.arange(h, dtype=context.dtype, device=context.device) + 0.5) / h
        xs = (torch.arange(w, dtype=context.dtype, device=context.device) + 0.5) / w
        ref = torch.stack(torch.meshgrid(xs, ys, indexing="xy"), -1).reshape(h * w, 2)
        x = self.norm1(src + self.attn(query, ref, self.value_levels(height_feat)))
        x = self.norm2(x + act(self.linear2, self.linear2(act(self.linear1, self.linear1(x)))))
        return x.transpose(1, 2).reshape(B, C, h, w)
