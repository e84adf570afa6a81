"""CenterPoint head (BEVHeight's BEVHeightHead): BEV trunk + neck, shared conv, one
SeparateHead per task; box decoding (CenterPointBBoxCoder) and circle NMS.
"""

from __future__ import annotations

import numpy as np
import torch
from torch import nn

from . import neck as neck_mod
from . import stages
from .backbone import bev_trunk
from .bev import bev_encode
from .layers import act, tag

HEAD_ORDER = ("reg", "height", "dim", "rot", "vel", "heatmap")


class ConvModule(nn.Module):
    """mmcv ConvModule(conv, BN, ReLU) with keys conv.* and bn.*."""

    def __init__(self, cin, cout, k, padding):
        super().__init__()
        self.conv = tag(nn.Conv2d(cin, cout, k, 1, padding, bias=False), "relu")
        self.bn = nn.BatchNorm2d(cout)

    def forward(self, x):
        return act(self.conv, self.bn(self.conv(x)))


class SeparateHead(nn.Module):
    def __init__(self, cin, heads: dict, head_conv, final_kernel, init_bias):
        super().__init__()
        self.heads = list(heads)
        for name, (classes, num_conv) in heads.items():
            layers = []
            c = cin
            for _ in range(num_conv - 1):
                layers.append(ConvModule(c, head_conv, final_kernel, final_kernel // 2))
                c = head_conv
            layers.append(tag(nn.Conv2d(c, classes, final_kernel, 1, final_kernel // 2, bias=True), "none"))
            seq = nn.Sequential(*layers)
            if name == "heatmap":
                nn.init.constant_(seq[-1].bias, init_bias)
            self.add_module(name, seq)

    def forward(self, x):
        # each head's last conv is its own layer; the ConvModules before it apply their activations
        return {name: act(getattr(self, name)[-1], getattr(self, name)(x)) for name in self.heads}


class BEVHead(nn.Module):
    def __init__(self, cfg: dict):
        super().__init__()
        h = cfg["head"]
        self.trunk = bev_trunk(cfg)
        self.neck = neck_mod.from_config(cfg["bev_neck"])
        self.shared_conv = ConvModule(h["in_channels"], h["share_conv_channels"], 3, 1)
        self.task_heads = nn.ModuleList()
        for classes in h["tasks"]:
            heads = {k: tuple(v) for k, v in h["common_heads"].items()}
            heads["heatmap"] = (len(classes), h["num_heatmap_convs"])
            self.task_heads.append(
                SeparateHead(h["share_conv_channels"], heads, h["head_conv"], h["final_kernel"], h["heatmap_init_bias"])
            )

    def forward(self, x, capture: dict | None = None) -> list[dict]:
        x = self.shared_conv(bev_encode(self.trunk, self.neck, x, capture))
        outs = [t(x) for t in self.task_heads]
        if capture is not None:
            for i, o in enumerate(outs):
                for k, v in o.items():
                    capture[stages.head(i, k)] = v
        return outs


def circle_nms(centers: np.ndarray, scores: np.ndarray, thresh: float, post_max_size: int) -> list[int]:
    """Greedy by descending score (stable on ties); a kept centre suppresses every
    later one within squared distance <= thresh. Arithmetic in float32 (float64 for
    float64 centres: the reference's float64 run)."""
    dt = np.float64 if centers.dtype == np.float64 else np.float32
    centers = centers.astype(dt)
    order = np.argsort(-scores, kind="stable")
    suppressed = np.zeros(len(scores), dtype=bool)
    keep = []
    for i in order:
        if suppressed[i]:
            continue
        keep.append(int(i))
        d = (centers[:, 0] - centers[i, 0]) ** 2 + (centers[:, 1] - centers[i, 1]) ** 2
        suppressed |= d <= dt(thresh)
    return keep[:post_max_size]


def decode_task(out: dict, cfg: dict) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
    """CenterPointBBoxCoder.decode for batch item 0 of one task.

    Top-K per class then top-K overall (K = min(max_num, H*W)); centre = cell
    index + reg, scaled by out_size_factor * voxel_size, offset by pc_range;
    dims = exp(dim); yaw = atan2(sin, cos). Keeps score > threshold and
    centres inside post_center_range. Returns boxes (N, 9) with z at the
    box centre, scores (N,), labels (N,) task-local.
    """
    c = cfg["coder"]
    heat = out["heatmap"][0:1].sigmoid()
    _, ncls, H, W = heat.shape
    K = min(c["max_num"], H * W)
    s, ind = torch.topk(heat.view(1, ncls, -1), K)
    ys = torch.div(ind, W, rounding_mode="floor").to(heat.dtype)
    xs = (ind % W).to(heat.dtype)
    score, top = torch.topk(s.view(1, -1), K)
    cls = torch.div(top, K, rounding_mode="floor")
    ind = ind.view(1, -1).gather(1, top)
    ys = ys.view(1, -1).gather(1, top)
    xs = xs.view(1, -1).gather(1, top)

    def g(name):
        f = out[name][0]
        return f.view(f.shape[0], -1)[:, ind[0]].t()  # (K, ch)

    reg = g("reg")
    xs = (xs[0] + reg[:, 0]) * c["out_size_factor"] * c["voxel_size"][0] + c["pc_range"][0]
    ys = (ys[0] + reg[:, 1]) * c["out_size_factor"] * c["voxel_size"][1] + c["pc_range"][1]
    rot = g("rot")
    yaw = torch.atan2(rot[:, 0], rot[:, 1])
    boxes = torch.cat([xs[:, None], ys[:, None], g("height"), g("dim").exp(), yaw[:, None], g("vel")], 1)
    lo = torch.tensor(c["post_center_range"][:3], dtype=boxes.dtype)
    hi = torch.tensor(c["post_center_range"][3:], dtype=boxes.dtype)
    mask = (boxes[:, :3] >= lo).all(1) & (boxes[:, :3] <= hi).all(1) & (score[0] > c["score_threshold"])
    return boxes[mask], score[0][mask], cls[0][mask]


def decode_boxes(outs: list[dict], cfg: dict) -> torch.Tensor:
    """All tasks -> (N, 11): x, y, z_bottom, l, w, h, yaw, vx, vy, score, label (global class index)."""
    rows = []
    offset = 0
    for t, out in enumerate(outs):
        boxes, scores, labels = decode_task(out, cfg)
        keep = circle_nms(
            boxes[:, :2].detach().cpu().numpy(),
            scores.detach().cpu().numpy(),
            cfg["nms"]["min_radius"][t],
            cfg["nms"]["post_max_size"],
        )
        keep = torch.tensor(keep, dtype=torch.long)
        b = boxes[keep].clone()
        b[:, 2] = b[:, 2] - b[:, 5] * 0.5  # centre -> bottom, as mmdet3d's LiDAR boxes
        rows.append(torch.cat([b, scores[keep][:, None], (labels[keep] + offset).to(b.dtype)[:, None]], 1))
        offset += len(cfg["head"]["tasks"][t])
    return torch.cat(rows, 0) if rows else torch.zeros(0, 11)
