"""ResNet (mmdet layout: conv1/bn1/layerN, pytorch style) for the image and the BEV trunk.

The same module serves both: the image backbone returns c2..c5, the BEV trunk
(in_channels = context channels, no max-pool, three stages) returns its input
followed by every stage output, which is what BEVHeight's head feeds its neck.
"""

from __future__ import annotations

import torch
from torch import nn

from .layers import ACTIVATIONS, RESIDUAL_ACT, ConvBNAct, act, tag

STAGE_BLOCKS = {18: (2, 2, 2, 2), 34: (3, 4, 6, 3), 50: (3, 4, 6, 3), 101: (3, 4, 23, 3)}


class BasicBlock(nn.Module):
    expansion = 1

    def __init__(self, inplanes: int, planes: int, stride: int = 1, downsample: nn.Module | None = None):
        super().__init__()
        self.conv1 = tag(nn.Conv2d(inplanes, planes, 3, stride, 1, bias=False), "relu")
        self.bn1 = nn.BatchNorm2d(planes)
        self.conv2 = tag(nn.Conv2d(planes, planes, 3, 1, 1, bias=False), "none")  # RESIDUAL_ACT after the add
        self.bn2 = nn.BatchNorm2d(planes)
        self.downsample = downsample

    def forward(self, x):
        identity = x if self.downsample is None else self.downsample(x)
        out = act(self.conv1, self.bn1(self.conv1(x)))
        out = act(self.conv2, self.bn2(self.conv2(out)))
        return ACTIVATIONS[RESIDUAL_ACT](out + identity)


class Bottleneck(nn.Module):
    expansion = 4

    def __init__(self, inplanes: int, planes: int, stride: int = 1, downsample: nn.Module | None = None):
        super().__init__()
        self.conv1 = tag(nn.Conv2d(inplanes, planes, 1, bias=False), "relu")
        self.bn1 = nn.BatchNorm2d(planes)
        # pytorch style: the stride sits on the 3x3 conv
        self.conv2 = tag(nn.Conv2d(planes, planes, 3, stride, 1, bias=False), "relu")
        self.bn2 = nn.BatchNorm2d(planes)
        self.conv3 = tag(nn.Conv2d(planes, planes * 4, 1, bias=False), "none")  # RESIDUAL_ACT after the add
        self.bn3 = nn.BatchNorm2d(planes * 4)
        self.downsample = downsample

    def forward(self, x):
        identity = x if self.downsample is None else self.downsample(x)
        out = act(self.conv1, self.bn1(self.conv1(x)))
        out = act(self.conv2, self.bn2(self.conv2(out)))
        out = act(self.conv3, self.bn3(self.conv3(out)))
        return ACTIVATIONS[RESIDUAL_ACT](out + identity)


class ResNet(nn.Module):
    def __init__(
        self,
        depth: int,
        in_channels: int = 3,
        base_channels: int = 64,
        stem_channels: int | None = None,
        num_stages: int = 4,
        strides=(1, 2, 2, 2),
        maxpool: bool = True,
    ):
        super().__init__()
        block = BasicBlock if depth in (18, 34) else Bottleneck
        stem = stem_channels or base_channels
        self.conv1 = tag(nn.Conv2d(in_channels, stem, 7, 2, 3, bias=False), "relu")
        self.bn1 = nn.BatchNorm2d(stem)
        self.maxpool = nn.MaxPool2d(3, 2, 1) if maxpool else None
        self.res_layers = []
        inplanes = stem
        for i in range(num_stages):
            planes = base_channels * 2**i
            layer = self._make_layer(block, inplanes, planes, STAGE_BLOCKS[depth][i], strides[i])
            inplanes = planes * block.expansion
            name = f"layer{i + 1}"
            self.add_module(name, layer)
            self.res_layers.append(name)
        self.out_channels = [base_channels * 2**i * block.expansion for i in range(num_stages)]

    @staticmethod
    def _make_layer(block, inplanes, planes, blocks, stride):
        downsample = None
        if stride != 1 or inplanes != planes * block.expansion:
            downsample = ConvBNAct(
                tag(nn.Conv2d(inplanes, planes * block.expansion, 1, stride, bias=False), "none"),
                nn.BatchNorm2d(planes * block.expansion),
            )
        layers = [block(inplanes, planes, stride, downsample)]
        layers += [block(planes * block.expansion, planes) for _ in range(1, blocks)]
        return nn.Sequential(*layers)

    def forward(self, x) -> list[torch.Tensor]:
        x = act(self.conv1, self.bn1(self.conv1(x)))
        if self.maxpool is not None:
            x = self.maxpool(x)
        outs = []
        for name in self.res_layers:
            x = getattr(self, name)(x)
            outs.append(x)
        return outs


def image_backbone(cfg: dict) -> ResNet:
    b = cfg["backbone"]
    return ResNet(b["depth"], 3, b["base_channels"], b["stem_channels"])


def bev_trunk(cfg: dict) -> ResNet:
    t = cfg["bev_trunk"]
    return ResNet(
        t["depth"],
        t["in_channels"],
        t["base_channels"],
        t["base_channels"],
        t["num_stages"],
        t["strides"],
        maxpool=False,
    )
