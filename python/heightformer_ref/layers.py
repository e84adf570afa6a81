"""Each layer's activation, stated once.

`tag(layer, name)` records the activation that follows a layer (after its
BatchNorm, where it has one, so directly after the layer once BN is folded).
The exporter writes it into the layer's manifest entry, and forward passes
apply it with `act(layer, y)`; no module applies an activation of a layer any
other way, so the manifest cannot say one thing and PyTorch do another.

The one activation that follows no single layer is the ReLU after a ResNet
block's residual add (`RESIDUAL_ACT`): the block's last conv is tagged "none",
and the engine applies the ReLU as part of the block.
"""

from __future__ import annotations

import torch
import torch.nn.functional as F
from torch import nn

# The manifest's activation names (python/README.md, "Weights format"); gelu is the exact (erf) one.
ACTIVATIONS = {"none": lambda y: y, "relu": F.relu, "sigmoid": torch.sigmoid, "gelu": F.gelu}
RESIDUAL_ACT = "relu"


def tag(module: nn.Module, activation: str) -> nn.Module:
    """Record the activation applied to this layer's output (read by the exporter and by `act`)."""
    if activation not in ACTIVATIONS:
        raise ValueError(f"unknown activation {activation!r}; one of {sorted(ACTIVATIONS)}")
    module._act = activation
    return module


def act(layer: nn.Module, y: torch.Tensor) -> torch.Tensor:
    """y, the output of `layer` (after its BatchNorm, if any), through the activation tagged on `layer`."""
    return ACTIVATIONS[layer._act](y)


class ConvBNAct(nn.Sequential):
    """A Sequential ending in a conv and its BatchNorm (children keyed 0, 1, … as in BEVHeight's
    checkpoints), then the activation tagged on that conv."""

    def forward(self, x):
        return act(self[-2], super().forward(x))


class Mlp(nn.Module):
    """fc1, its activation, fc2 (activation "none"), with keys fc1.* and fc2.*."""

    def __init__(self, cin: int, hidden: int, cout: int, activation: str = "relu"):
        super().__init__()
        self.fc1 = tag(nn.Linear(cin, hidden), activation)
        self.fc2 = tag(nn.Linear(hidden, cout), "none")

    def forward(self, x):
        return act(self.fc2, self.fc2(act(self.fc1, self.fc1(x))))
