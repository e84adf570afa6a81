"""BatchNorm statistics of a random model calibrated on real frames (`export --random --calibrate ROOT`).

Random weights with made-up BN statistics let activations drift by orders of
magnitude through a deep network, which a trained network does not do; that
makes rounding comparisons unrepresentative. Calibration keeps the random
weights and BN affine terms (model.randomize_: gamma in [0.75, 1.25], beta about
N(0, 0.1)) and sets each BatchNorm2d's running mean and variance to the
per-channel mean and variance of its input on the calibration frames, so each
BN output has per-channel mean beta and standard deviation gamma there: about
unit scale, layer after layer, like a trained network.

All frames go through the network as one batch (memory grows with their
number), in eval mode: a forward
pre-hook sets each BN's statistics from its input (float64 moments over batch
and pixels) just before that BN normalises it, so every later layer is
calibrated on already calibrated inputs, and eval mode afterwards computes
exactly what the calibration saw. (Train-mode BN would store the unbiased
variance, would run dropout, and with one frame per forward would normalise
each frame by its own statistics.) A BN that sees one value per frame (the
ASPP's image-pool branch) is calibrated on N values only: use more frames
where that matters.

The camera BatchNorm1d is set explicitly from the frames' 27-value camera
vectors: mean as measured, variance at least 1, so a value that does not vary
across the frames (the resize, the BEV augmentation) is centred, not divided by
sqrt(eps).

BN statistics alone leave two things a trained network does not have, and
`calibrate_` (what `--calibrate` runs) sets them too:

- Residual branches at full unit scale. Trained ResNets keep their residual
  responses small against the identity path (He et al. 2016, Deep Residual
  Learning, section 4.2 and Fig. 7; ImageNet training recipes start the last BN
  of each branch at zero). Random branches at unit scale make a deep network
  chaotic instead: every random conv + BN + ReLU multiplies a relative
  perturbation by about 1.2 (a conv's inputs, ReLU outputs, have mean^2 / E[x^2]
  = 1/pi, which BN subtracts; mean-field theory of BN, Yang et al. 2019), so ResNet-101's 33
  bottlenecks amplify float32 rounding 1000-fold. `RESIDUAL_SCALE` multiplies
  the affine terms of each branch's last BN (Bottleneck.bn3, BasicBlock.bn2)
  before the statistics are measured.
- Head outputs of any size. Random heatmap logits put half of the BEV cells
  above the score threshold, so every task fills its NMS budget with
  near-tied boxes, where a trained head scores a few cells per object above
  it; each heatmap class gets the bias that puts `HEATMAP_POSITIVES` cells per
  calibration frame above the coder's threshold. Random size logits reach
  exp(10) m; each regression output's last conv is scaled and shifted so that
  every channel spans the range `HEAD_OUTPUTS` gives it on the frames.
"""

from __future__ import annotations

import math
from contextlib import contextmanager
from pathlib import Path

import torch
from torch import nn

from . import calib
from .backbone import BasicBlock, Bottleneck
from .export import ChannelMoments, WeightsError
from .preprocess import load_rgb, preprocess

CAMERA_VAR_FLOOR = 1.0
RESIDUAL_SCALE = 0.2
HEATMAP_POSITIVES = 8
# The range [low, high] of each regression output over the BEV cells, as a trained CenterPoint
# head keeps them: offsets within the cell, box bottoms within 2 m of the reference plane, log
# sizes of 0.3-20 m, sin/cos of the yaw, speeds to 5 m/s. (Ranges, not spreads: BEV features
# are heavy-tailed, the cells near the camera pool hundreds of points, and the heatmap peaks
# sit at those cells.)
HEAD_OUTPUTS = {
    "reg": (0.0, 1.0),
    "height": (-2.0, 2.0),
    "dim": (math.log(0.3), math.log(20.0)),
    "rot": (-1.0, 1.0),
    "vel": (-5.0, 5.0),
}
IMAGE_SUFFIXES = (".jpg", ".jpeg", ".png")


def _images(d: Path) -> dict[str, Path]:
    return {p.stem: p for p in sorted(d.iterdir()) if p.suffix.lower() in IMAGE_SUFFIXES} if d.is_dir() else {}


def find_frames(root) -> tuple[str, list[tuple[str, Path, tuple]]]:
    """(layout, [(frame id, image, calibration files)]) of a DAIR-V2X-I root (image/,
    calib/camera_intrinsic/, calib/virtuallidar_to_camera/) or a Rope3D one (image_2/,
    calib/, denorm/ at the root or in training/ and validation/), sorted by id."""
    root = Path(root)
    if not root.is_dir():
        raise calib.CalibError(f"{root}: no such dataset folder")
    if (root / "calib" / "camera_intrinsic").is_dir():
        c = root / "calib"
        frames = [
            (i, p, (c / "camera_intrinsic" / f"{i}.json", c / "virtuallidar_to_camera" / f"{i}.json"))
            for i, p in _images(root / "image").items()
        ]
        layout = "dair-v2x-i"
    else:
        frames = []
        for split in (root, root / "training", root / "validation"):
            for i, p in _images(split / "image_2").items():
                frames.append((i, p, (split / "calib" / f"{i}.txt", split / "denorm" / f"{i}.txt")))
        layout = "rope3d"
    frames = sorted((f for f in frames if all(q.is_file() for q in f[2])), key=lambda f: f[0])
    if not frames:
        raise calib.CalibError(
            f"{root}: no frames with an image and calibration (DAIR-V2X-I: image/, calib/camera_intrinsic/, "
            "calib/virtuallidar_to_camera/; Rope3D: image_2/, calib/, denorm/)"
        )
    return layout, frames


def load_frames(root, cfg: dict, n: int) -> tuple[dict, torch.Tensor, dict]:
    """The first n frames of ROOT as one batch: (description, images (n, 3, H, W), mats), each
    camera moved into the config's height reference plane, as dump and train do."""
    if n < 1:
        raise WeightsError(f"calibration needs at least one frame, not {n}")
    layout, frames = find_frames(root)
    frames = frames[:n]
    images, mats = [], []
    for _, img, files in frames:
        rgb = load_rgb(img)
        load = calib.load_dair if layout == "dair-v2x-i" else calib.load_rope3d
        cam = calib.to_reference(load(*files, rgb.shape[:2]), cfg["height_reference"])
        images.append(preprocess(rgb, cfg))
        mats.append(cam.with_resize(cfg["image"]["height"], cfg["image"]["width"]).mats())
    desc = {"root": str(root), "layout": layout, "frames": [f[0] for f in frames]}
    return desc, torch.cat(images), {k: torch.cat([m[k] for m in mats]) for k in mats[0]}


@torch.no_grad()
def calibrate_bn_(model: nn.Module, image: torch.Tensor, mats: dict) -> nn.Module:
    """Sets every BatchNorm's running statistics from one batch of frames (in place; see the
    module docstring); weights and biases stay as they are. Returns the model, in eval mode."""
    model.eval()
    cam_bn = model.backbone.height_net.bn  # its input is the camera vector itself
    mom = ChannelMoments()
    mom.add(mats["camera_vector"])
    mean, var = mom.mean_var()
    cam_bn.running_mean.copy_(mean)
    cam_bn.running_var.copy_(var.clamp_min(CAMERA_VAR_FLOOR))
    seen = set()

    def hook(bn, inputs):
        mom = ChannelMoments()
        mom.add(inputs[0])
        mean, var = mom.mean_var()
        bn.running_mean.copy_(mean)
        bn.running_var.copy_(var)
        seen.add(bn)

    bns = [m for m in model.modules() if isinstance(m, nn.BatchNorm2d)]
    hooks = [bn.register_forward_pre_hook(hook) for bn in bns]
    try:
        model(image, mats)
    finally:
        for h in hooks:
            h.remove()
    if len(seen) != len(bns):
        raise WeightsError(f"BN calibration: {len(bns) - len(seen)} BatchNorm layers were not reached")
    return model


@torch.no_grad()
def scale_residual_branches_(model: nn.Module, scale: float) -> nn.Module:
    """Multiplies the affine terms of each residual branch's last BN by `scale` (in place)."""
    for m in model.modules():
        last = m.bn3 if isinstance(m, Bottleneck) else m.bn2 if isinstance(m, BasicBlock) else None
        if last is not None:
            last.weight.mul_(scale)
            last.bias.mul_(scale)
    return model


@contextmanager
def _head_outputs(model: nn.Module):
    """{(task, head): (last conv, its output without its bias)} of the forward passes run inside."""
    convs = {(t, name): getattr(task, name)[-1] for t, task in enumerate(model.head.task_heads) for name in task.heads}
    seen = {}

    def hook(key, conv, output):
        seen[key] = (conv, output - conv.bias.view(1, -1, 1, 1))

    hooks = [c.register_forward_hook(lambda m, _i, o, k=k: hook(k, m, o)) for k, c in convs.items()]
    try:
        yield seen
    finally:
        for h in hooks:
            h.remove()
    if len(seen) != len(convs):
        raise WeightsError(f"head calibration: {len(convs) - len(seen)} head outputs were not reached")


@torch.no_grad()
def _set_head_(model: nn.Module, seen: dict, frames: int, positives: int) -> None:
    thr = model.cfg["coder"]["score_threshold"]
    logit_thr = torch.logit(torch.tensor(thr, dtype=torch.float64))
    for (_, name), (c, out) in seen.items():
        z = out.transpose(0, 1).reshape(c.out_channels, -1).double()
        if name == "heatmap":
            k = positives * frames
            if not 0 < k < z.shape[1]:
                raise WeightsError(f"head calibration: {positives} cells per frame of {z.shape[1] // frames}")
            top = z.topk(k + 1, dim=1).values  # threshold half-way between the k-th and (k+1)-th
            c.bias.copy_((logit_thr - (top[:, k - 1] + top[:, k]) / 2).to(c.bias.dtype))
            continue
        if name not in HEAD_OUTPUTS:
            raise WeightsError(f"head calibration: no output statistics for head {name!r}")
        low, high = HEAD_OUTPUTS[name]
        zmin, zmax = z.min(dim=1).values, z.max(dim=1).values
        gain = (high - low) / (zmax - zmin).clamp_min(1e-12)
        c.weight.mul_(gain.view(-1, 1, 1, 1).to(c.weight.dtype))
        c.bias.copy_((low - zmin * gain).to(c.bias.dtype))


@torch.no_grad()
def calibrate_head_(model: nn.Module, image: torch.Tensor, mats: dict, positives: int) -> nn.Module:
    """Sets the last conv of every task head from its output on the frames (in place): the
    regression outputs span `HEAD_OUTPUTS`' range per channel over the frames' cells (weight
    scaled, bias set); each heatmap class gets the bias that puts `positives` cells per frame
    above the coder's score threshold."""
    model.eval()
    with _head_outputs(model) as seen:
        model(image, mats)
    _set_head_(model, seen, image.shape[0], positives)
    return model


def calibrate_(model: nn.Module, image: torch.Tensor, mats: dict) -> dict:
    """Trained-like statistics for a random model (see the module docstring): residual branches
    scaled, BN statistics measured, head outputs set. Returns what it did, for the manifest."""
    scale_residual_branches_(model, RESIDUAL_SCALE)
    # one pass: the heads' last convs see the outputs of BatchNorms calibrated just before
    with _head_outputs(model) as seen:
        calibrate_bn_(model, image, mats)
    _set_head_(model, seen, image.shape[0], HEATMAP_POSITIVES)
    return {"residual_scale": RESIDUAL_SCALE, "heatmap_positives_per_frame": HEATMAP_POSITIVES}
