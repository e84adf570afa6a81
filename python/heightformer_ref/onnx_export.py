"""ONNX export of the network: image + camera tensors in, head outputs out.

    python -m heightformer_ref.onnx_export --weights weights/tiny --out out/tiny.onnx [--check]

Opset 19 (DeformConv needs it); TorchScript exporter (dynamo=False). Inputs,
batch 1: image (1,3,H,W); intrin, ida, sensor2ego, bda (each 1x4x4), which
give the height net's camera vector; geometry (1,D,h,w,3), float64: the
frustum's ego positions, which depend on the camera alone, so the caller
computes them once per camera (`lift.get_geometry`), as the engine does, and
the graph only pools with them. Outputs: head.<task>.<out>, raw
(before sigmoid / exp), in the manifest's stage order. Voxel pooling
exports as ScatterElements(reduction=add); DMSC sampling as GridSample.
"""

from __future__ import annotations

import argparse
import sys
import warnings
from pathlib import Path

import numpy as np
import torch
from torch import nn

from .calib import camera_vector, synthetic_camera
from .configs import ConfigError
from .export import WeightsError, load_export
from .lift import create_frustum, get_geometry

OPSET = 19
CAMERA_INPUTS = ("intrin", "ida", "sensor2ego", "bda")
INPUTS = ("image", *CAMERA_INPUTS, "geometry")


def _register_deform_conv():
    from torch.onnx import register_custom_op_symbolic
    from torch.onnx import symbolic_helper as sh

    @sh.parse_args("v", "v", "v", "v", "v", "i", "i", "i", "i", "i", "i", "i", "i", "b")
    def deform_conv2d(g, x, weight, offset, mask, bias, sh_, sw, ph, pw, dh, dw, groups, offset_groups, use_mask):
        if use_mask:
            raise RuntimeError("modulated deformable conv is not used by this model")
        kh, kw = sh.get_tensor_sizes(weight)[2:] if hasattr(sh, "get_tensor_sizes") else weight.type().sizes()[2:]
        return g.op(
            "DeformConv",
            x,
            weight,
            offset,
            bias,
            kernel_shape_i=[kh, kw],
            strides_i=[sh_, sw],
            pads_i=[ph, pw, ph, pw],
            dilations_i=[dh, dw],
            group_i=groups,
            offset_group_i=offset_groups,
        )

    register_custom_op_symbolic("torchvision::deform_conv2d", deform_conv2d, OPSET)


class OnnxWrapper(nn.Module):
    def __init__(self, model):
        super().__init__()
        self.model = model
        self.names = [
            f"head.{i}.{k}"
            for i, t in enumerate(model.cfg["head"]["tasks"])
            for k in list(model.cfg["head"]["common_heads"]) + ["heatmap"]
        ]

    def forward(self, image, intrin, ida, sensor2ego, bda, geometry):
        mats = {"intrin": intrin, "ida": ida, "sensor2ego": sensor2ego, "bda": bda, "geometry": geometry}
        mats["camera_vector"] = camera_vector(mats)
        outs = self.model(image, mats)
        return tuple(o[k] for o in outs for k in list(self.model.cfg["head"]["common_heads"]) + ["heatmap"])


def example_inputs(cfg: dict, seed: int = 0):
    H, W = cfg["image"]["height"], cfg["image"]["width"]
    g = torch.Generator().manual_seed(seed)
    image = torch.randn(1, 3, H, W, generator=g)
    mats = synthetic_camera().with_resize(H, W).mats()
    geometry = get_geometry(create_frustum(cfg), mats)
    return (image,) + tuple(mats[k] for k in CAMERA_INPUTS) + (geometry,)


def export_onnx(model, path, inputs=None) -> list[str]:
    _register_deform_conv()
    Path(path).parent.mkdir(parents=True, exist_ok=True)
    wrapper = OnnxWrapper(model).eval()
    inputs = inputs if inputs is not None else example_inputs(model.cfg)
    with warnings.catch_warnings():
        # shapes are static per config: the tracer's constant-shape warnings are expected
        warnings.simplefilter("ignore", torch.jit.TracerWarning)
        torch.onnx.export(
            wrapper,
            inputs,
            str(path),
            opset_version=OPSET,
            dynamo=False,
            input_names=list(INPUTS),
            output_names=wrapper.names,
            do_constant_folding=True,
        )
    return wrapper.names


def check_onnx(model, path, inputs=None) -> dict:
    """Run onnxruntime and PyTorch on the same inputs; relative L2 error per output."""
    import onnxruntime as ort

    inputs = inputs if inputs is not None else example_inputs(model.cfg)
    wrapper = OnnxWrapper(model).eval()
    with torch.no_grad():
        ref = wrapper(*inputs)
    so = ort.SessionOptions()
    so.intra_op_num_threads = 2
    sess = ort.InferenceSession(str(path), so, providers=["CPUExecutionProvider"])
    feed = {n: t.numpy() for n, t in zip(INPUTS, inputs)}
    got = sess.run(wrapper.names, feed)
    errs = {}
    for n, r, o in zip(wrapper.names, ref, got):
        r = r.numpy().astype(np.float64)
        errs[n] = float(np.linalg.norm(o - r) / max(np.linalg.norm(r), 1e-30))
    return errs


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(
        prog="python -m heightformer_ref.onnx_export",
        description=__doc__,
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    ap.add_argument("--weights", required=True, help="export folder")
    ap.add_argument("--out", required=True)
    ap.add_argument("--check", action="store_true", help="compare onnxruntime with PyTorch")
    a = ap.parse_args(argv)
    torch.set_num_threads(2)
    try:
        model = load_export(a.weights)
    except (WeightsError, ConfigError) as e:
        print(f"error: {e}", file=sys.stderr)
        return 2
    export_onnx(model, a.out)
    print(f"wrote {a.out} (opset {OPSET})")
    if a.check:
        errs = check_onnx(model, a.out)
        worst = max(errs, key=errs.get)
        print(f"onnxruntime vs PyTorch: max relative L2 {errs[worst]:.2e} ({worst})")
        return 0 if errs[worst] <= 1e-5 else 1
    return 0


if __name__ == "__main__":
    sys.exit(main())
