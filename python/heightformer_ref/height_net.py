"""HeightNet (BEVHeight): camera-aware gates, context branch, height branch.

    x ──reduce_conv──┬── context_se(x, mlp_c(cam)) ── context_conv ──────────> context  (C_ctx)
                     └── height_se(x, mlp_h(cam)) ── BasicBlocks ── ASPP ── DCN ──> height_feat (C_mid)
                                                                       └─ height_layer ─> height logits (D)

`cam` is the 27-value camera vector (calib.camera_vector) after BatchNorm1d.
For a fixed camera both gates are constants per channel.
"""

from __future__ import annotations

import torch
from torch import nn
from torchvision.ops import deform_conv2d

from .backbone import BasicBlock
from .layers import ConvBNAct, Mlp, act, tag


class SELayer(nn.Module):
    def __init__(self, channels):
        super().__init__()
        self.conv_reduce = tag(nn.Conv2d(channels, channels, 1), "relu")
        self.conv_expand = tag(nn.Conv2d(channels, channels, 1), "sigmoid")

    def forward(self, x, x_se):
        gate = act(self.conv_expand, self.conv_expand(act(self.conv_reduce, self.conv_reduce(x_se))))
        return x * gate


class _ASPPModule(nn.Module):
    def __init__(self, cin, cout, k, padding, dilation):
        super().__init__()
        self.atrous_conv = tag(nn.Conv2d(cin, cout, k, 1, padding, dilation, bias=False), "relu")
        self.bn = nn.BatchNorm2d(cout)

    def forward(self, x):
        return act(self.atrous_conv, self.bn(self.atrous_conv(x)))


class ASPP(nn.Module):
    def __init__(self, cin, mid, dilations=(1, 6, 12, 18)):
        super().__init__()
        self.aspp1 = _ASPPModule(cin, mid, 1, 0, dilations[0])
        self.aspp2 = _ASPPModule(cin, mid, 3, dilations[1], dilations[1])
        self.aspp3 = _ASPPModule(cin, mid, 3, dilations[2], dilations[2])
        self.aspp4 = _ASPPModule(cin, mid, 3, dilations[3], dilations[3])
        self.global_avg_pool = ConvBNAct(
            nn.AdaptiveAvgPool2d((1, 1)), tag(nn.Conv2d(cin, mid, 1, bias=False), "relu"), nn.BatchNorm2d(mid)
        )
        self.conv1 = tag(nn.Conv2d(mid * 5, mid, 1, bias=False), "relu")
        self.bn1 = nn.BatchNorm2d(mid)
        self.dropout = nn.Dropout(0.5)

    def forward(self, x):
        x5 = self.global_avg_pool(x)
        # BEVHeight upsamples the 1x1 pooled map bilinearly (align_corners): a broadcast.
        x5 = x5.expand(-1, -1, x.shape[2], x.shape[3])
        x = torch.cat([self.aspp1(x), self.aspp2(x), self.aspp3(x), self.aspp4(x), x5], dim=1)
        return self.dropout(act(self.conv1, self.bn1(self.conv1(x))))


class DeformConv2dPack(nn.Module):
    """Deformable conv v1 as mmcv's DCN: offsets from a plain conv, no mask, no bias.

    Offset channels are (dy, dx) per kernel tap, tap-major, per deform group,
    the layout shared by mmcv, torchvision and ONNX DeformConv.
    """

    def __init__(self, cin, cout, k=3, stride=1, padding=1, dilation=1, groups=1, deform_groups=1):
        super().__init__()
        self.stride, self.padding, self.dilation = stride, padding, dilation
        self.groups, self.deform_groups = groups, deform_groups
        self.weight = nn.Parameter(torch.empty(cout, cin // groups, k, k))
        nn.init.kaiming_uniform_(self.weight, nonlinearity="relu")
        self.conv_offset = tag(nn.Conv2d(cin, deform_groups * 2 * k * k, k, stride, padding, dilation), "none")
        nn.init.zeros_(self.conv_offset.weight)
        nn.init.zeros_(self.conv_offset.bias)
        tag(self, "none")

    def forward(self, x):
        offset = act(self.conv_offset, self.conv_offset(x))
        # torchvision infers offset groups from offset's channel count; weight groups from weight.
        y = deform_conv2d(x, offset, self.weight, None, (self.stride,) * 2, (self.padding,) * 2, (self.dilation,) * 2)
        return act(self, y)


class HeightNet(nn.Module):
    def __init__(self, cfg: dict):
        super().__init__()
        c = cfg["height_net"]
        cin, mid, ctx = c["in_channels"], c["mid_channels"], c["context_channels"]
        d = cfg["height_bins"]["num"]
        self.reduce_conv = ConvBNAct(tag(nn.Conv2d(cin, mid, 3, 1, 1), "relu"), nn.BatchNorm2d(mid))
        self.context_conv = tag(nn.Conv2d(mid, ctx, 1), "none")
        self.bn = nn.BatchNorm1d(c["camera_dims"])
        self.height_mlp = Mlp(c["camera_dims"], mid, mid)
        self.height_se = SELayer(mid)
        self.context_mlp = Mlp(c["camera_dims"], mid, mid)
        self.context_se = SELayer(mid)
        layers = [BasicBlock(mid, mid) for _ in range(c["num_basic_blocks"])]
        if c["aspp"]:
            layers.append(ASPP(mid, mid, c["aspp_dilations"]))
        if c["dcn"]:
            if mid % c["dcn_groups"]:
                raise ValueError("mid_channels must divide by dcn_groups")
            layers.append(DeformConv2dPack(mid, mid, 3, 1, 1, 1, c["dcn_groups"], c["dcn_deform_groups"]))
        self.height_conv = nn.Sequential(*layers)
        self.height_layer = tag(nn.Conv2d(mid, d, 1), "none")

    def forward(self, x, camera_vector):
        """x: neck output (B, C_in, h, w); camera_vector: (B, 27).

        Returns (height logits (B, D, h, w), context (B, C_ctx, h, w), height_feat (B, C_mid, h, w)).
        """
        cam = self.bn(camera_vector)
        x = self.reduce_conv(x)
        context = self.context_conv(self.context_se(x, self.context_mlp(cam)[..., None, None]))
        context = act(self.context_conv, context)
        height_feat = self.height_conv(self.height_se(x, self.height_mlp(cam)[..., None, None]))
        return act(self.height_layer, self.height_layer(height_feat)), context, height_feat
