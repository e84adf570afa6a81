"""VPF: Voxel Pooling Former, a small ViT over the pooled BEV map, added back as a residual.

tokens = patch_embed(bev) + pos_embed           conv k=p, s=p; tokens row-major over (y, x)
tokens = [x + attn(LN1 x); x + mlp(LN2 x)] * depth   (pre-norm)
bev   += unpatchify(proj_out(LN tokens))        feature index = c*p*p + py*p + px
"""

from __future__ import annotations

import math

import torch
from torch import nn

from .layers import Mlp, act, tag


class Attention(nn.Module):
    """qkv = one Linear; output split [q | k | v], each heads-major."""

    def __init__(self, dim: int, heads: int):
        super().__init__()
        self.heads = heads
        self.qkv = tag(nn.Linear(dim, dim * 3), "none")
        self.proj = tag(nn.Linear(dim, dim), "none")

    def forward(self, x):
        B, N, D = x.shape
        qkv = act(self.qkv, self.qkv(x)).view(B, N, 3, self.heads, D // self.heads).permute(2, 0, 3, 1, 4)
        q, k, v = qkv[0], qkv[1], qkv[2]
        a = (q @ k.transpose(-2, -1)) * (1.0 / math.sqrt(D // self.heads))
        return act(self.proj, self.proj((a.softmax(-1) @ v).transpose(1, 2).reshape(B, N, D)))


class Block(nn.Module):
    def __init__(self, dim, heads, mlp_ratio, activation):
        super().__init__()
        hidden = int(dim * mlp_ratio)
        self.norm1 = nn.LayerNorm(dim)
        self.attn = Attention(dim, heads)
        self.norm2 = nn.LayerNorm(dim)
        self.mlp = Mlp(dim, hidden, dim, activation)

    def forward(self, x):
        x = x + self.attn(self.norm1(x))
        return x + self.mlp(self.norm2(x))


class VPF(nn.Module):
    def __init__(self, cfg: dict):
        super().__init__()
        v = cfg["vpf"]
        c = cfg["height_net"]["context_channels"]
        nx = int((cfg["voxel"]["x"][1] - cfg["voxel"]["x"][0]) / cfg["voxel"]["x"][2])
        ny = int((cfg["voxel"]["y"][1] - cfg["voxel"]["y"][0]) / cfg["voxel"]["y"][2])
        p, d = v["patch"], v["embed_dim"]
        self.p = p
        self.patch_embed = tag(nn.Conv2d(c, d, p, p), "none")
        self.pos_embed = nn.Parameter(torch.randn(1, (ny // p) * (nx // p), d) * 0.02)
        self.layers = nn.ModuleList([Block(d, v["heads"], v["mlp_ratio"], v["activation"]) for _ in range(v["depth"])])
        self.norm = nn.LayerNorm(d)
        self.proj_out = tag(nn.Linear(d, c * p * p), "none")
        # zero-initialised output: an untrained VPF is the identity
        nn.init.zeros_(self.proj_out.weight)
        nn.init.zeros_(self.proj_out.bias)

    def forward(self, bev):
        B, C, Y, X = bev.shape
        p = self.p
        t = act(self.patch_embed, self.patch_embed(bev)).flatten(2).transpose(1, 2) + self.pos_embed
        for blk in self.layers:
            t = blk(t)
        t = act(self.proj_out, self.proj_out(self.norm(t)))  # (B, N, C*p*p)
        t = t.view(B, Y // p, X // p, C, p, p).permute(0, 3, 1, 4, 2, 5).reshape(B, C, Y, X)
        return bev + t
