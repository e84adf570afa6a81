"""The whole network, with BEVHeight's module tree:

    backbone (image -> pooled BEV)             head (pooled BEV -> task outputs)
      img_backbone  ResNet  -> c2..c5            [vpf lives in backbone, before the trunk]
      img_neck      SECONDFPN -> stride-16 map    trunk  ResNet, no max-pool
      height_net    HeightNet                      neck   SECONDFPN
      dmsc          DMSC (optional)               shared_conv, task_heads[i]
      vpf           VPF  (optional)

forward(image, mats) returns the head outputs; pass `capture={}` to also get
every named stage of DESIGN.md.
"""

from __future__ import annotations

import copy

import torch
from torch import nn

from . import configs, stages
from . import neck as neck_mod
from .backbone import image_backbone
from .dmsc import DMSC
from .head import BEVHead, decode_boxes
from .height_net import HeightNet
from .lift import create_frustum, get_geometry
from .voxel_pool import grid_params, voxel_pool
from .vpf import VPF


class LiftSplat(nn.Module):
    def __init__(self, cfg: dict):
        super().__init__()
        self.cfg = cfg
        self.img_backbone = image_backbone(cfg)
        self.img_neck = neck_mod.from_config(cfg["neck"])
        self.height_net = HeightNet(cfg)
        self.dmsc = DMSC(cfg) if cfg["dmsc"]["enabled"] else None
        self.vpf = VPF(cfg) if cfg["vpf"]["enabled"] else None
        self.register_buffer("frustum", create_frustum(cfg), persistent=False)
        lower, size, num = grid_params(cfg)
        self.register_buffer("voxel_lower", lower, persistent=False)
        self.register_buffer("voxel_size", size, persistent=False)
        self.voxel_num = num

    def forward(self, image, mats, capture: dict | None = None):
        cap = capture if capture is not None else {}
        c = self.img_backbone(image)
        for i, f in enumerate(c):
            cap[stages.backbone(i)] = f
        x = self.img_neck(c)
        cap[stages.NECK] = x
        logits, context, height_feat = self.height_net(x, mats["camera_vector"])
        prob = logits.softmax(1)
        cap[stages.CONTEXT] = context
        cap[stages.HEIGHT_FEAT] = height_feat
        cap[stages.HEIGHT_PROB] = prob
        if self.dmsc is not None:
            context = self.dmsc(context, height_feat)
            cap[stages.DMSC] = context
        # per camera: a caller running many frames of one camera may pass it in (the ONNX graph does)
        geom = mats["geometry"] if "geometry" in mats else get_geometry(self.frustum, mats)
        cap[stages.GEOMETRY] = geom
        volume = prob.unsqueeze(-1) * context.permute(0, 2, 3, 1).unsqueeze(1)  # (B, D, h, w, C)
        bev = voxel_pool(geom, volume, self.voxel_lower, self.voxel_size, self.voxel_num)
        cap[stages.VOXEL_POOL] = bev
        if self.vpf is not None:
            bev = self.vpf(bev)
            cap[stages.VPF] = bev
        return bev


class HeightFormer(nn.Module):
    def __init__(self, cfg: dict):
        super().__init__()
        configs.validate(cfg)
        self.cfg = cfg
        self.backbone = LiftSplat(cfg)
        self.head = BEVHead(cfg)

    def forward(self, image, mats, capture: dict | None = None) -> list[dict]:
        if capture is not None:
            capture[stages.INPUT] = image
        return self.head(self.backbone(image, mats, capture), capture)

    def detect(self, image, mats, capture: dict | None = None) -> torch.Tensor:
        outs = self.forward(image, mats, capture)
        boxes = decode_boxes(outs, self.cfg)
        if capture is not None:
            capture[stages.BOXES] = boxes
        return boxes


def as_float64(model: HeightFormer) -> HeightFormer:
    """A float64 copy computing what `model` computes, for a yardstick of float32 rounding:
    the same (float32) weights upcast exactly, and the buffers derived from the config
    (frustum, voxel grid) recomputed in float64 rather than upcast from their float32 rounding."""
    m = copy.deepcopy(model).double()
    ls = m.backbone
    ls.frustum = create_frustum(m.cfg, torch.float64)
    ls.voxel_lower, ls.voxel_size, _ = grid_params(m.cfg, torch.float64)
    return m


def build(cfg_or_name) -> HeightFormer:
    cfg = configs.get_config(cfg_or_name) if isinstance(cfg_or_name, str) else cfg_or_name
    return HeightFormer(cfg).eval()


@torch.no_grad()
def randomize_(model: nn.Module, seed: int = 0, scale: float = 1.0) -> nn.Module:
    """Random weights and BN statistics, so that parity tests exercise every term
    (zero-initialised offsets, identity VPF or unit BN would hide mistakes)."""
    g = torch.Generator().manual_seed(seed)
    for name, m in model.named_modules():
        if isinstance(m, (nn.BatchNorm1d, nn.BatchNorm2d)):
            m.weight.copy_(torch.rand(m.weight.shape, generator=g) * 0.5 + 0.75)
            m.bias.copy_(torch.randn(m.bias.shape, generator=g) * 0.1)
            m.running_mean.copy_(torch.randn(m.running_mean.shape, generator=g) * 0.1)
            m.running_var.copy_(torch.rand(m.running_var.shape, generator=g) * 0.5 + 0.5)
        elif isinstance(m, nn.LayerNorm):
            m.weight.copy_(torch.rand(m.weight.shape, generator=g) * 0.5 + 0.75)
            m.bias.copy_(torch.randn(m.bias.shape, generator=g) * 0.1)
    for name, p in model.named_parameters():
        if name.endswith((".weight", "pos_embed")) and p.dim() >= 2:
            fan_in = p[0].numel() if p.dim() > 1 else 1
            if "ConvTranspose" in type(model.get_submodule(name.rsplit(".", 1)[0])).__name__:
                fan_in = p.shape[0]
            p.copy_(torch.randn(p.shape, generator=g) * (scale / max(fan_in, 1) ** 0.5))
        elif name.endswith(".bias") and not _is_norm(model, name):
            p.copy_(torch.randn(p.shape, generator=g) * 0.05)
    return model


def _is_norm(model, name):
    m = model.get_submodule(name.rsplit(".", 1)[0])
    return isinstance(m, (nn.BatchNorm1d, nn.BatchNorm2d, nn.LayerNorm))
