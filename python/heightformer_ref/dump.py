"""Stage dump: every named stage for one image, from exported weights.

    python -m heightformer_ref.dump --weights weights/tiny --image a.jpg \
        --rope3d-calib calib/a.txt --rope3d-denorm denorm/a.txt --out out/a.safetensors
    (or --dair-intrinsic X.json --dair-extrinsic Y.json, or --synthetic-camera)

Writes <out>.safetensors (one f32 tensor per stage, batch dimension dropped)
and <out>.json (weights, image, calibration and preprocessing used).

--float64 also runs the same reference in float64 (the float32 weights upcast,
preprocessing, camera and every op in float64) and writes <out>.f64.safetensors
with the same stage names, F64; <out>.json names it under "float64". That run is
the yardstick for the float32 reference's own rounding error and the engine's.
"""

from __future__ import annotations

import argparse
import hashlib
import json
import os
import sys
from pathlib import Path

import numpy as np
import torch
from safetensors.torch import save_file

from . import calib as calib_mod
from . import preprocess as pre
from .configs import ConfigError
from .export import WeightsError, load_export
from .model import as_float64

DUMP_FORMAT = "heightformer.stage_dump"


def _sha(path) -> str:
    h = hashlib.sha256()
    with open(path, "rb") as f:
        for chunk in iter(lambda: f.read(1 << 20), b""):
            h.update(chunk)
    return h.hexdigest()


def run_stages(model, image: torch.Tensor, camera: calib_mod.Camera, dtype: torch.dtype = torch.float32) -> dict:
    """Every stage for one image; `dtype` is the model's, the image's and the camera's."""
    cfg = model.cfg
    cam = camera.with_resize(cfg["image"]["height"], cfg["image"]["width"])
    cap = {}
    with torch.no_grad():
        model.detect(image, cam.mats(dtype=dtype), cap)
    out = {}
    for k, v in cap.items():
        v = v.detach().to(dtype)
        out[k] = (v if k == "boxes" else v[0]).contiguous()
    return out


def float64_path(out: Path) -> Path:
    """<out>.f64.safetensors beside <out>.safetensors."""
    return out.with_name(out.stem + ".f64.safetensors")


def write_dump(stages: dict, meta: dict, out, stages64: dict | None = None) -> tuple[Path, Path]:
    """Writes <out>.safetensors and <out>.json (and <out>.f64.safetensors from `stages64`),
    each through a temporary file, so no reader sees half a dump."""
    out = Path(out)
    if out.suffix != ".safetensors":
        out = out.with_suffix(".safetensors")
    out.parent.mkdir(parents=True, exist_ok=True)
    js = out.with_suffix(".json")
    meta = dict(
        meta,
        format=DUMP_FORMAT,
        format_version=1,
        stages={k: {"shape": list(v.shape), "dtype": "f32"} for k, v in stages.items()},
    )
    files = {out: stages}
    if stages64 is not None:
        meta["float64"] = float64_path(out).name
        files[float64_path(out)] = stages64
    tmps = {p: p.with_name(p.name + ".tmp") for p in (*files, js)}
    for p, t in files.items():
        save_file(t, str(tmps[p]), metadata={"format": DUMP_FORMAT})
    tmps[js].write_text(json.dumps(meta, indent=1) + "\n")
    for p, tmp in tmps.items():
        os.replace(tmp, p)
    return out, js


def rel_l2(a: torch.Tensor, b: torch.Tensor) -> float:
    """|a - b| / |b| in float64 (0 for two empty or all-zero tensors)."""
    a, b = a.double(), b.double()
    d = (a - b).norm().item()
    return d / b.norm().item() if d else 0.0


def synthetic_image(h: int = 1080, w: int = 1920, seed: int = 0) -> np.ndarray:
    """Deterministic test picture: smooth gradients plus integer-hash noise (no RNG library)."""
    y, x = np.mgrid[0:h, 0:w].astype(np.int64)
    n = (x * 73856093 ^ y * 19349663 ^ seed * 83492791) % 61
    r = (x * 255 // max(w - 1, 1) + n) % 256
    g = (y * 255 // max(h - 1, 1) + 2 * n) % 256
    b = ((x + y) * 3 + 3 * n) % 256
    return np.stack([r, g, b], -1).astype(np.uint8)


def add_input_args(ap: argparse.ArgumentParser) -> None:
    """Weights, image, calibration and preprocessing options (shared with `precision`)."""
    ap.add_argument("--weights", required=True, help="export folder (manifest.json + model.safetensors)")
    ap.add_argument("--image", help="image file; omit for the built-in synthetic picture")
    ap.add_argument("--dair-intrinsic")
    ap.add_argument("--dair-extrinsic", help="calib/virtuallidar_to_camera/<id>.json")
    ap.add_argument("--rope3d-calib")
    ap.add_argument("--rope3d-denorm")
    ap.add_argument("--synthetic-camera", action="store_true", help="6 m high, 12 deg pitch, f=2000 px")
    ap.add_argument(
        "--virtual-lidar-height",
        type=float,
        help="height of a DAIR virtual-LiDAR plane above the road (for a model measuring from the road)",
    )
    ap.add_argument("--resize-rule", default=pre.RULES[0], choices=pre.RULES)
    ap.add_argument("--threads", type=int, default=2)


def read_inputs(a, cfg: dict) -> tuple[np.ndarray, dict, calib_mod.Camera, str]:
    """(RGB image, its description, camera in the model's reference plane, calibration kind)."""
    if a.image:
        rgb = pre.load_rgb(a.image)
        image_meta = {"path": str(a.image), "sha256": _sha(a.image)}
    else:
        rgb = synthetic_image()
        image_meta = {"synthetic": "dump.synthetic_image(1080, 1920, seed=0)"}
    size = rgb.shape[:2]
    if a.dair_intrinsic or a.dair_extrinsic:
        if not (a.dair_intrinsic and a.dair_extrinsic):
            raise calib_mod.CalibError("DAIR calibration needs both --dair-intrinsic and --dair-extrinsic")
        cam = calib_mod.load_dair(a.dair_intrinsic, a.dair_extrinsic, size)
        kind = "dair-v2x-i"
    elif a.rope3d_calib or a.rope3d_denorm:
        if not (a.rope3d_calib and a.rope3d_denorm):
            raise calib_mod.CalibError("Rope3D calibration needs both --rope3d-calib and --rope3d-denorm")
        cam = calib_mod.load_rope3d(a.rope3d_calib, a.rope3d_denorm, size)
        kind = "rope3d"
    elif a.synthetic_camera:
        cam = calib_mod.synthetic_camera(source_size=size)
        kind = "synthetic"
    else:
        raise calib_mod.CalibError("give a calibration: --dair-*, --rope3d-* or --synthetic-camera")
    if a.virtual_lidar_height is not None:
        cam = calib_mod.replace(cam, plane_above_road=a.virtual_lidar_height)
    # The model lifts into the plane it was trained with, whatever the layout.
    return rgb, image_meta, calib_mod.to_reference(cam, cfg["height_reference"]), kind


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(
        prog="python -m heightformer_ref.dump",
        description=__doc__,
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    add_input_args(ap)
    ap.add_argument("--out", required=True, help="output path, <name>.safetensors")
    ap.add_argument(
        "--float64",
        action="store_true",
        help="also run the reference in float64 and write <out>.f64.safetensors (the rounding yardstick)",
    )
    a = ap.parse_args(argv)
    torch.set_num_threads(a.threads)
    try:
        model = load_export(a.weights)
        rgb, image_meta, cam, kind = read_inputs(a, model.cfg)
        x = pre.preprocess(rgb, model.cfg, a.resize_rule)
        stages = run_stages(model, x, cam)
        stages64 = None
        if a.float64:
            x64 = pre.preprocess(rgb, model.cfg, a.resize_rule, torch.float64)
            stages64 = run_stages(as_float64(model), x64, cam, torch.float64)
        net_cam = cam.with_resize(model.cfg["image"]["height"], model.cfg["image"]["width"])
        meta = {
            "weights": {
                "dir": str(a.weights),
                "name": model.cfg["name"],
                "manifest_sha256": _sha(Path(a.weights) / "manifest.json"),
                "safetensors_sha256": _sha(Path(a.weights) / "model.safetensors"),
            },
            "image": image_meta,
            "calib": {
                "kind": kind,
                "camera": net_cam.to_json(),
                "camera_vector": net_cam.mats()["camera_vector"][0].tolist(),
            },
            "preprocessing": pre.describe(model.cfg, a.resize_rule, rgb),
            "torch": torch.__version__,
        }
        t, j = write_dump(stages, meta, a.out, stages64)
    except (WeightsError, ConfigError, calib_mod.CalibError, pre.ImageError) as e:
        print(f"error: {e}", file=sys.stderr)
        return 2
    print(f"wrote {t} ({len(stages)} stages, {stages['boxes'].shape[0]} boxes) and {j}")
    if stages64 is not None:
        print(f"wrote {float64_path(t)} ({stages64['boxes'].shape[0]} boxes); float32 vs float64, relative L2:")
        for k, v in stages.items():
            if k != "boxes" and v.shape == stages64[k].shape:
                print(f"  {k:32s} {rel_l2(v, stages64[k]):.2e}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
