"""Per-layer float32 rounding against float64, inside one part of the network.

    python -m heightformer_ref.precision --weights weights/tiny --image a.png \\
        --dair-intrinsic K.json --dair-extrinsic E.json [--under backbone.height_net]

Runs the export in float32 and in float64 (as `dump --float64`) and prints, for
every module under --under (a module name prefix; Identity and Dropout aside)
in call order:

    rms, max    scale of its float64 output
    in, out     relative L2 of the float32 run against the float64 run, at the
                module's first tensor input and at its output
    own         the module alone in float32, fed the float64 run's inputs
                rounded to float32, against the float64 output: the rounding it adds
    gain        out / in: how much it amplifies the error it receives

A tuple output (the height net's) is reported by its first tensor.
"""

from __future__ import annotations

import argparse
import sys

import torch
from torch import nn

from . import dump
from . import preprocess as pre
from .calib import CalibError
from .configs import ConfigError
from .export import WeightsError, load_export
from .model import as_float64


def _first(x):
    """The first tensor in a (nested) module output: a tensor, tuple, list or dict."""
    if isinstance(x, torch.Tensor):
        return x
    for t in x.values() if isinstance(x, dict) else x:
        if (f := _first(t)) is not None:
            return f
    return None


def _as_float32(x):
    if isinstance(x, torch.Tensor):
        return x.float() if x.is_floating_point() else x
    if isinstance(x, (list, tuple)):
        return type(x)(_as_float32(t) for t in x)
    if isinstance(x, dict):
        return {k: _as_float32(v) for k, v in x.items()}
    return x


def trace(model, image, mats, names) -> dict:
    """name -> (inputs, output) of each module's first call."""
    seen = {}

    def hook(_mod, inputs, output, name):
        seen.setdefault(name, (inputs, output))

    hooks = [model.get_submodule(n).register_forward_hook(lambda m, i, o, n=n: hook(m, i, o, n)) for n in names]
    try:
        with torch.no_grad():
            model(image, mats)
    finally:
        for h in hooks:
            h.remove()
    return seen


def profile(model, rgb, cam, under: str, rule: str = pre.RULES[0]) -> list[dict]:
    cfg = model.cfg
    skip = (nn.Identity, nn.Dropout)
    names = [n for n, m in model.named_modules() if n.startswith(under) and not isinstance(m, skip)]
    net_cam = cam.with_resize(cfg["image"]["height"], cfg["image"]["width"])
    m64 = as_float64(model)
    t32 = trace(model, pre.preprocess(rgb, cfg, rule), net_cam.mats(), names)
    t64 = trace(m64, pre.preprocess(rgb, cfg, rule, torch.float64), net_cam.mats(dtype=torch.float64), names)
    rows = []
    for n in [n for n in t64 if n in t32]:  # call order
        (i32, o32), (i64, o64) = t32[n], t64[n]
        o32, o64 = _first(o32), _first(o64)
        with torch.no_grad():
            own = model.get_submodule(n)(*_as_float32(i64))
        tin = [k for k, t in enumerate(i64) if isinstance(t, torch.Tensor) and t.is_floating_point()]
        e_in = dump.rel_l2(i32[tin[0]], i64[tin[0]]) if tin else 0.0
        e_out = dump.rel_l2(o32, o64)
        rows.append(
            {
                "name": n,
                "type": type(model.get_submodule(n)).__name__,
                "rms": o64.pow(2).mean().sqrt().item(),
                "max": o64.abs().max().item(),
                "in": e_in,
                "out": e_out,
                "own": dump.rel_l2(_first(own), o64),
                "gain": e_out / e_in if e_in else float("nan"),
            }
        )
    return rows


def format_rows(rows: list[dict], prefix: str = "") -> str:
    lines = [f"{'module':52s} {'type':16s} {'rms':>9s} {'max':>9s} {'in':>8s} {'out':>8s} {'own':>8s} {'gain':>7s}"]
    for r in rows:
        name = r["name"][len(prefix) :].lstrip(".") or r["name"]
        lines.append(
            f"{name:52s} {r['type']:16s} {r['rms']:9.3g} {r['max']:9.3g} {r['in']:8.1e} {r['out']:8.1e} "
            f"{r['own']:8.1e} {r['gain']:7.1f}"
        )
    return "\n".join(lines)


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(
        prog="python -m heightformer_ref.precision",
        description=__doc__,
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    dump.add_input_args(ap)
    ap.add_argument("--under", default="backbone.height_net", help="module name prefix (default: the height net)")
    a = ap.parse_args(argv)
    torch.set_num_threads(a.threads)
    try:
        model = load_export(a.weights)
        rgb, _, cam, _ = dump.read_inputs(a, model.cfg)
        if not any(n.startswith(a.under) for n, _ in model.named_modules()):
            raise WeightsError(f"{a.weights}: no module named {a.under}...")
        rows = profile(model, rgb, cam, a.under, a.resize_rule)
    except (WeightsError, ConfigError, CalibError, pre.ImageError) as e:
        print(f"error: {e}", file=sys.stderr)
        return 2
    print(format_rows(rows, a.under))
    return 0


if __name__ == "__main__":
    sys.exit(main())
