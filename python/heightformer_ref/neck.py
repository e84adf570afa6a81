"""SECONDFPN: per level an up- or down-sampling layer + BN + ReLU, then concat.

Stride s >= 1 is a transposed conv (kernel = stride = s); s < 1 is a conv
with kernel = stride = 1/s. No bias; BN eps 1e-3 as in mmdet3d.
"""

from __future__ import annotations

import torch
from torch import nn

from .layers import ConvBNAct, tag


class SECONDFPN(nn.Module):
    def __init__(self, in_channels, upsample_strides, out_channels, bn_eps=1e-3):
        super().__init__()
        blocks = []
        for cin, s, cout in zip(in_channels, upsample_strides, out_channels):
            if s >= 1:
                k = int(round(s))
                up = nn.ConvTranspose2d(cin, cout, k, k, bias=False)
            else:
                k = int(round(1 / s))
                up = nn.Conv2d(cin, cout, k, k, bias=False)
            blocks.append(ConvBNAct(tag(up, "relu"), nn.BatchNorm2d(cout, eps=bn_eps)))
        self.deblocks = nn.ModuleList(blocks)

    def forward(self, feats: list[torch.Tensor]) -> torch.Tensor:
        return torch.cat([blk(f) for blk, f in zip(self.deblocks, feats)], dim=1)


def from_config(c: dict) -> SECONDFPN:
    return SECONDFPN(c["in_channels"], c["upsample_strides"], c["out_channels"], c["bn_eps"])
