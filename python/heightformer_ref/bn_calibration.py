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
"""

from __future__ import annotations

from pathlib import Path

import torch
from torch import nn

from . import calib
from .export import ChannelMoments, WeightsError
from .preprocess import load_rgb, preprocess

CAMERA_VAR_FLOOR = 1.0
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
