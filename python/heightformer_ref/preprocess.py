"""Image preprocessing, specified so that another implementation can match it exactly.

1. Decode to 8-bit RGB (H0 x W0). Any decoder; the dump records a hash of the pixels.
2. Geometry (calib.ida_for_resize): r = max(fh/H0, fw/W0); resized size
   (new_w, new_h) = (floor(W0 r + 1e-6), floor(H0 r + 1e-6)); crop window
   x0 = floor(max(0, new_w - fw) / 2), y0 = new_h - fh, size fw x fh.
3. Resampling, rule "bilinear-half-pixel" (the default): network pixel (x, y)
   reads resized pixel (x + x0, y + y0), whose source position is
       sx = max((x + x0 + 0.5) * (W0 / new_w) - 0.5, 0)      (float64)
       ix = min(floor(sx), W0 - 1), jx = min(ix + 1, W0 - 1), ax = f32(sx - ix)
   (same for y), and the value, in float32 on 0..255, is
       (1-ay) * ((1-ax) p[iy,ix] + ax p[iy,jx]) + ay * ((1-ax) p[jy,ix] + ax p[jy,jx]).
   No antialiasing. An image already at network size is passed through unchanged.
   Rule "pil-bicubic" reproduces BEVHeight's PIL resize (for its checkpoints).
4. Channels in config image.channel_order ("rgb", or "bgr" as BEVHeight feeds),
   then (v - mean[c]) / std[c] in float32 with mean/std indexed by network channel.

`dtype=torch.float64` runs steps 3 and 4 in float64 instead (ax, ay, the blend,
mean and std): the float64 yardstick of `dump --float64`.
"""

from __future__ import annotations

import hashlib
from pathlib import Path

import numpy as np
import torch

from .calib import ida_for_resize

RULES = ("bilinear-half-pixel", "pil-bicubic")


class ImageError(ValueError):
    pass


def load_rgb(path) -> np.ndarray:
    from PIL import Image, UnidentifiedImageError

    p = Path(path)
    if not p.is_file():
        raise ImageError(f"{p}: image not found")
    try:
        with Image.open(p) as im:
            return np.asarray(im.convert("RGB"))
    except (UnidentifiedImageError, OSError) as e:
        raise ImageError(f"{p}: cannot decode image ({e})") from None


def _axis(n_out: int, offset: int, n_src: int, n_resized: int, dt=np.float32):
    s = (np.arange(n_out, dtype=np.float64) + offset + 0.5) * (n_src / n_resized) - 0.5
    s = np.maximum(s, 0.0)
    i = np.minimum(np.floor(s).astype(np.int64), n_src - 1)
    j = np.minimum(i + 1, n_src - 1)
    a = (s - i).astype(dt)
    return i, j, a


def resize_bilinear(rgb: np.ndarray, fh: int, fw: int, dt=np.float32) -> np.ndarray:
    H0, W0 = rgb.shape[:2]
    _, info = ida_for_resize(H0, W0, fh, fw)
    new_w, new_h = info["resize_dims"]
    x0, y0 = info["crop"][:2]
    if (H0, W0) == (fh, fw):
        return rgb.astype(dt)
    ix, jx, ax = _axis(fw, x0, W0, new_w, dt)
    iy, jy, ay = _axis(fh, y0, H0, new_h, dt)
    p = rgb.astype(dt)
    ax, ay = ax[None, :, None], ay[:, None, None]
    top = (1 - ax) * p[iy][:, ix] + ax * p[iy][:, jx]
    bot = (1 - ax) * p[jy][:, ix] + ax * p[jy][:, jx]
    return ((1 - ay) * top + ay * bot).astype(dt)


def resize_pil(rgb: np.ndarray, fh: int, fw: int) -> np.ndarray:
    from PIL import Image

    H0, W0 = rgb.shape[:2]
    _, info = ida_for_resize(H0, W0, fh, fw)
    im = Image.fromarray(rgb).resize(tuple(info["resize_dims"]), Image.BICUBIC).crop(tuple(info["crop"]))
    return np.asarray(im).astype(np.float32)


def preprocess(
    rgb: np.ndarray, cfg: dict, rule: str = "bilinear-half-pixel", dtype: torch.dtype = torch.float32
) -> torch.Tensor:
    """uint8 RGB (H0, W0, 3) -> network input (1, 3, H, W) float32 (or float64)."""
    if rgb.ndim != 3 or rgb.shape[2] != 3 or rgb.dtype != np.uint8:
        raise ImageError(f"expected an 8-bit RGB image, got {rgb.dtype} {rgb.shape}")
    if rule not in RULES:
        raise ImageError(f"unknown resize rule {rule!r}; one of {RULES}")
    im = cfg["image"]
    fh, fw = im["height"], im["width"]
    if dtype not in (torch.float32, torch.float64):
        raise ValueError(f"preprocess: dtype {dtype} is neither float32 nor float64")
    dt = np.float64 if dtype == torch.float64 else np.float32
    # PIL resamples in 8 bits: exact in either float type
    x = resize_bilinear(rgb, fh, fw, dt) if rule == RULES[0] else resize_pil(rgb, fh, fw).astype(dt)
    if im["channel_order"] == "bgr":
        x = x[..., ::-1]
    mean = np.asarray(im["mean"], dt)
    std = np.asarray(im["std"], dt)
    x = (x - mean) / std
    return torch.from_numpy(np.ascontiguousarray(x.transpose(2, 0, 1)))[None]


def describe(cfg: dict, rule: str, rgb: np.ndarray) -> dict:
    H0, W0 = rgb.shape[:2]
    _, info = ida_for_resize(H0, W0, cfg["image"]["height"], cfg["image"]["width"])
    return {
        "decode": "8-bit RGB",
        "decoded_size": [H0, W0],
        "decoded_sha256": hashlib.sha256(np.ascontiguousarray(rgb).tobytes()).hexdigest(),
        "resize_rule": rule,
        "resize": info["resize"],
        "resize_dims_wh": info["resize_dims"],
        "crop_xyxy": info["crop"],
        "network_size_hw": [cfg["image"]["height"], cfg["image"]["width"]],
        "channel_order": cfg["image"]["channel_order"],
        "mean": cfg["image"]["mean"],
        "std": cfg["image"]["std"],
        "spec": "python/heightformer_ref/preprocess.py docstring",
    }
