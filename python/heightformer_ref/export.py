"""Checkpoint -> weights/<name>/{manifest.json, model.safetensors}.

    python -m heightformer_ref.export --checkpoint X.ckpt --config bevheight_r101_dair --out weights/r101
    python -m heightformer_ref.export --random --config tiny --out weights/tiny
    python -m heightformer_ref.export --random --config tiny --calibrate samples/dair --out weights/tiny-cal

--calibrate ROOT (with --random) gives the random weights a trained network's
statistics, measured on the first --calibrate-frames frames of a DAIR-V2X-I or
Rope3D root: every BatchNorm's statistics, so activations keep about unit
scale; residual branches small against the identity path; heatmap biases that
put a few cells per frame above the score threshold; regression outputs in a
trained head's ranges (see bn_calibration.py).

Reads our checkpoints (torch.save of {"format": CHECKPOINT_FORMAT, "config", "state_dict"}),
BEVHeight Lightning checkpoints (keys prefixed `model.`) and bare state dicts.
BatchNorm2d is folded into the conv before it; see python/README.md for the manifest.
"""

from __future__ import annotations

import argparse
import copy
import hashlib
import json
import os
import sys
import tempfile
from pathlib import Path

import torch
from safetensors.torch import load_file, save_file
from torch import nn

from . import configs, stages
from .calib import CalibError
from .height_net import DeformConv2dPack
from .model import HeightFormer, build, randomize_
from .preprocess import ImageError

CHECKPOINT_FORMAT = "heightformer_ref.checkpoint"
MANIFEST_FORMAT = "heightformer.weights"
MANIFEST_VERSION = 1

# Buffers BEVHeight saves that our model derives from the config.
BEVHEIGHT_DERIVED = ("backbone.frustum", "backbone.voxel_size", "backbone.voxel_coord", "backbone.voxel_num")


def bevheight_checkpoint(model: nn.Module) -> dict:
    """What BEVHeight's Lightning module saves for this network (`state_dict` with
    `model.`-prefixed keys: the network's own keys, which are BEVHeight's names, plus
    the derived buffers its LSSFPN registers: frustum, voxel size, coord and num)."""
    bb = model.backbone
    sd = {"model." + k: v for k, v in model.state_dict().items()}
    sd["model.backbone.frustum"] = bb.frustum.clone()
    sd["model.backbone.voxel_num"] = torch.tensor(bb.voxel_num)
    sd["model.backbone.voxel_size"] = bb.voxel_size.clone()
    sd["model.backbone.voxel_coord"] = bb.voxel_lower + bb.voxel_size / 2
    return {"epoch": 3, "global_step": 10, "pytorch-lightning_version": "1.5.10", "state_dict": sd}


class WeightsError(ValueError):
    pass


# ---------------------------------------------------------------- BN folding


def conv_bn_pairs(model: nn.Module) -> list[tuple[str, str]]:
    """(conv name, bn name) for every BatchNorm2d, found structurally:
    in a Sequential the BN follows its conv; elsewhere bnK pairs convK, bn pairs conv/atrous_conv."""
    pairs = []
    for prefix, mod in model.named_modules():
        pre = prefix + "." if prefix else ""
        children = list(mod.named_children())
        if isinstance(mod, nn.Sequential):
            for (na, a), (nb, b) in zip(children, children[1:]):
                if isinstance(b, nn.BatchNorm2d) and isinstance(a, (nn.Conv2d, nn.ConvTranspose2d)):
                    pairs.append((pre + na, pre + nb))
            continue
        names = dict(children)
        for n, c in children:
            if not isinstance(c, nn.BatchNorm2d):
                continue
            cands = ["conv" + n[2:]] if n.startswith("bn") and n != "bn" else ["conv", "atrous_conv"]
            conv = next((k for k in cands if isinstance(names.get(k), (nn.Conv2d, nn.ConvTranspose2d))), None)
            if conv is None:
                raise WeightsError(f"no convolution found before BatchNorm {pre + n}")
            pairs.append((pre + conv, pre + n))
    bns = {n for n, m in model.named_modules() if isinstance(m, nn.BatchNorm2d)}
    missing = bns - {b for _, b in pairs}
    if missing:
        raise WeightsError(f"BatchNorm layers without a preceding conv: {sorted(missing)}")
    return pairs


@torch.no_grad()
def fold_bn_(model: nn.Module) -> nn.Module:
    """Fold every BatchNorm2d into its conv (in place); the BN becomes Identity."""
    for conv_name, bn_name in conv_bn_pairs(model):
        conv, bn = model.get_submodule(conv_name), model.get_submodule(bn_name)
        scale = bn.weight / torch.sqrt(bn.running_var + bn.eps)
        w = conv.weight
        if isinstance(conv, nn.ConvTranspose2d):  # weight (in, out/groups, k, k)
            w.mul_(scale.view(1, -1, 1, 1))
        else:
            w.mul_(scale.view(-1, 1, 1, 1))
        b = conv.bias if conv.bias is not None else torch.zeros_like(bn.running_mean)
        conv.bias = nn.Parameter((b - bn.running_mean) * scale + bn.bias)
        conv._folded_bn = bn_name
        parent, _, leaf = bn_name.rpartition(".")
        setattr(model.get_submodule(parent) if parent else model, leaf, nn.Identity())
    return model


class ChannelMoments:
    """Per-channel mean and (biased) variance of (B, C, ...) tensors, accumulated in float64
    over any number of them: what a BatchNorm2d's running statistics describe."""

    def __init__(self):
        self.s1, self.s2, self.n = 0.0, 0.0, 0

    def add(self, x: torch.Tensor) -> None:
        dims = (0, *range(2, x.dim()))
        x = x.double()
        self.s1 = self.s1 + x.sum(dims)
        self.s2 = self.s2 + (x * x).sum(dims)
        self.n += x.numel() // x.shape[1]

    def mean_var(self) -> tuple[torch.Tensor, torch.Tensor]:
        mean = self.s1 / self.n
        return mean, (self.s2 / self.n - mean * mean).clamp_min(0.0)


@torch.no_grad()
def unfold_bn(folded: HeightFormer, batches) -> HeightFormer:
    """A trainable model (with BatchNorm) computing what a BN-folded one computes.

    Folding loses the BN statistics, and training restarts normalising by batch
    statistics, so each BN is rebuilt from the statistics of its conv's output on
    `batches` (iterable of (image, mats)): running mean/var are that output's
    per-channel mean/var and the affine part undoes the normalisation, so in eval mode
    the model equals the folded one exactly and in train mode up to batch noise."""
    model = HeightFormer(folded.cfg)
    pairs = conv_bn_pairs(model)
    acc: dict[str, ChannelMoments] = {}
    hooks = []
    for conv_name, _ in pairs:
        conv = folded.get_submodule(conv_name)

        def hook(mod, _inp, out, name=conv_name):
            acc.setdefault(name, ChannelMoments()).add(out - mod.bias.view(1, -1, 1, 1))

        hooks.append(conv.register_forward_hook(hook))
    was_training = folded.training
    folded.eval()
    try:
        n = 0
        for image, mats in batches:
            folded(image, mats)
            n += 1
    finally:
        for h in hooks:
            h.remove()
        folded.train(was_training)
    if n == 0 or len(acc) != len(pairs):
        raise WeightsError("unfold_bn: no calibration batch reached every convolution")
    sd = dict(folded.state_dict())
    own = model.state_dict()
    for conv_name, bn_name in pairs:
        mean, var = acc[conv_name].mean_var()
        std = torch.sqrt(var + model.get_submodule(bn_name).eps)
        bias = sd.pop(f"{conv_name}.bias")
        if f"{conv_name}.bias" in own:  # a conv with its own bias: the BN carries it now
            sd[f"{conv_name}.bias"] = torch.zeros_like(own[f"{conv_name}.bias"])
        sd[f"{bn_name}.running_mean"] = mean.float()
        sd[f"{bn_name}.running_var"] = var.float()
        sd[f"{bn_name}.weight"] = std.float()
        sd[f"{bn_name}.bias"] = (mean + bias.double()).float()
        sd[f"{bn_name}.num_batches_tracked"] = torch.zeros((), dtype=torch.long)
    load_state(model, sd, "unfold_bn")
    return model


# ---------------------------------------------------------------- layer list


def _t(key: str, t: torch.Tensor) -> dict:
    return {"key": key, "shape": list(t.shape), "dtype": "f32"}


def layer_entries(model: nn.Module) -> list[dict]:
    """One entry per parameterised layer, in module order; covers every state_dict tensor."""
    sd = model.state_dict()
    layers = []
    for name, m in model.named_modules():
        pre = name + "."
        e = None
        if isinstance(m, DeformConv2dPack):
            k = m.weight.shape[-1]
            e = {
                "op": "deform_conv2d",
                "attrs": {
                    "kernel": [k, k],
                    "stride": [m.stride] * 2,
                    "padding": [m.padding] * 2,
                    "dilation": [m.dilation] * 2,
                    "groups": m.groups,
                    "deform_groups": m.deform_groups,
                    "offset_layer": pre + "conv_offset",
                    "offset_layout": "dy,dx per tap, tap-major, per deform group",
                },
                "tensors": {"weight": _t(pre + "weight", m.weight)},
            }
        elif isinstance(m, nn.Conv2d):
            e = {
                "op": "conv2d",
                "attrs": {
                    "kernel": list(m.kernel_size),
                    "stride": list(m.stride),
                    "padding": list(m.padding),
                    "dilation": list(m.dilation),
                    "groups": m.groups,
                },
            }
        elif isinstance(m, nn.ConvTranspose2d):
            e = {
                "op": "conv_transpose2d",
                "attrs": {
                    "kernel": list(m.kernel_size),
                    "stride": list(m.stride),
                    "padding": list(m.padding),
                    "output_padding": list(m.output_padding),
                    "dilation": list(m.dilation),
                    "groups": m.groups,
                    "weight_layout": "in,out/groups,kh,kw",
                },
            }
        elif isinstance(m, nn.Linear):
            e = {
                "op": "linear",
                "attrs": {"in_features": m.in_features, "out_features": m.out_features, "weight_layout": "out,in"},
            }
        elif isinstance(m, nn.LayerNorm):
            e = {"op": "layer_norm", "attrs": {"eps": m.eps, "normalized_shape": list(m.normalized_shape)}}
        elif isinstance(m, nn.BatchNorm1d):
            e = {
                "op": "batch_norm1d",
                "attrs": {"eps": m.eps},
                "tensors": {r: _t(pre + r, getattr(m, r)) for r in ("weight", "bias", "running_mean", "running_var")},
            }
        elif isinstance(m, nn.BatchNorm2d):
            raise WeightsError(f"BatchNorm {name} was not folded")
        if e is not None:
            if "tensors" not in e:
                e["tensors"] = {
                    r: _t(pre + r, getattr(m, r)) for r in ("weight", "bias") if getattr(m, r, None) is not None
                }
            e = {"name": name, **e, "folded_bn": hasattr(m, "_folded_bn")}
            if hasattr(m, "_folded_bn"):
                e["bn"] = m._folded_bn
            if hasattr(m, "_act"):
                e["activation"] = m._act
            layers.append(e)
        if hasattr(m, "pos_embed") and isinstance(m.pos_embed, nn.Parameter):
            layers.append(
                {
                    "name": pre + "pos_embed",
                    "op": "position_embedding",
                    "attrs": {"add_to": "tokens"},
                    "tensors": {"weight": _t(pre + "pos_embed", m.pos_embed)},
                    "folded_bn": False,
                }
            )
        if name.endswith("dmsc") and m is not None and hasattr(m, "temperature"):
            layers.append(
                {
                    "name": pre + "pos",
                    "op": "sine_position_encoding",
                    "attrs": {
                        "temperature": m.temperature,
                        "normalize": True,
                        "scale": 6.283185307179586,
                        "offset": -0.5,
                        "eps": 1e-6,
                        "order": "y then x; sin,cos interleaved",
                    },
                    "tensors": {},
                    "folded_bn": False,
                }
            )
    covered = {t["key"] for e in layers for t in e["tensors"].values()}
    extra = {k for k in sd if not k.endswith("num_batches_tracked")} - covered
    if extra:
        raise WeightsError(f"tensors not described by any layer: {sorted(extra)}")
    return layers


def stage_names(cfg: dict) -> list[str]:
    return stages.names(cfg)


# ---------------------------------------------------------------- checkpoints


def _sha256(path: Path) -> str:
    h = hashlib.sha256()
    with open(path, "rb") as f:
        for chunk in iter(lambda: f.read(1 << 20), b""):
            h.update(chunk)
    return h.hexdigest()


def read_checkpoint(path, allow_pickle: bool = False) -> tuple[dict, dict | None, str]:
    """Returns (state_dict, config or None, kind)."""
    path = Path(path)
    if not path.is_file():
        raise WeightsError(f"{path}: checkpoint not found")
    if path.suffix == ".safetensors":
        return load_file(str(path)), None, "safetensors"
    try:
        obj = torch.load(path, map_location="cpu", weights_only=not allow_pickle)
    except Exception as e:  # noqa: BLE001 - torch raises many types here
        hint = "" if allow_pickle else " (if it holds Python objects beyond tensors, retry with --allow-pickle)"
        raise WeightsError(f"{path}: cannot read checkpoint: {str(e).splitlines()[0]}{hint}") from None
    if not isinstance(obj, dict):
        raise WeightsError(f"{path}: expected a dict, got {type(obj).__name__}")
    if obj.get("format") == CHECKPOINT_FORMAT:
        return dict(obj["state_dict"]), obj.get("config"), "heightformer_ref"
    if isinstance(obj.get("model"), dict) and isinstance(obj.get("config"), dict) and "optim" in obj:
        # A training checkpoint of heightformer_ref.train (model, optimiser, config, ...).
        return dict(obj["model"]), obj["config"], "heightformer_ref_train"
    if "state_dict" in obj and isinstance(obj["state_dict"], dict):
        sd = obj["state_dict"]
        if sd and all(k.startswith("model.") for k in sd):
            return {k[len("model.") :]: v for k, v in sd.items()}, None, "bevheight_lightning"
        return dict(sd), None, "state_dict"
    if all(isinstance(v, torch.Tensor) for v in obj.values()):
        if obj and all(k.startswith("model.") for k in obj):
            return {k[len("model.") :]: v for k, v in obj.items()}, None, "bevheight_lightning"
        return dict(obj), None, "state_dict"
    raise WeightsError(f"{path}: no 'state_dict' in checkpoint (keys: {sorted(obj)[:10]})")


# Earlier config names, kept for existing exports; checkpoints are matched to the new ones.
CONFIG_ALIASES = {"bevheight_r50_dair": "bevheight_r50_dair_140", "bevheight_r101_dair": "bevheight_r101_dair_140"}


def _problems(cfg: dict, sd: dict) -> list[str]:
    """Everything that keeps a state dict from fitting a config: derived buffers
    (frustum, voxel grid), then every missing, unexpected and misshapen key, against
    the model built on the meta device (no memory)."""
    with torch.device("meta"):
        model = HeightFormer(cfg)
    out = []
    if "backbone.frustum" in sd and tuple(sd["backbone.frustum"].shape) != tuple(model.backbone.frustum.shape):
        out.append(f"frustum {tuple(sd['backbone.frustum'].shape)} vs {tuple(model.backbone.frustum.shape)}")
    if "backbone.voxel_num" in sd:
        got = [int(v) for v in sd["backbone.voxel_num"].tolist()]
        if got != list(model.backbone.voxel_num):
            out.append(f"voxel grid {got} vs {list(model.backbone.voxel_num)}")
    own = {k: tuple(v.shape) for k, v in model.state_dict().items() if not k.endswith("num_batches_tracked")}
    keys = [k for k in sd if k not in BEVHEIGHT_DERIVED and not k.endswith("num_batches_tracked")]
    # Most telling first: wrong shapes, then keys of another layout, then what is absent.
    out += [
        f"{k}: checkpoint {tuple(sd[k].shape)} vs model {own[k]}"
        for k in keys
        if k in own and tuple(sd[k].shape) != own[k]
    ]
    out += [f"unexpected {k}" for k in keys if k not in own]
    out += [f"missing {k}" for k in own if k not in sd]
    return out


def _named_configs() -> list[str]:
    return [n for n in configs.CONFIGS if not n.startswith("micro") and n not in CONFIG_ALIASES]


def fitting_configs(sd: dict) -> list[str]:
    """The named configs (test models and earlier names aside) a state dict fits."""
    return [n for n in _named_configs() if not _problems(configs.get_config(n), sd)]


def closest_config(sd: dict) -> tuple[str, str]:
    """The named config a state dict comes nearest to fitting, and why it does not."""
    scored = [(len(p), n, p) for n in _named_configs() for p in [_problems(configs.get_config(n), sd)]]
    _, name, p = min(scored)
    return name, f"{len(p)} problem(s): {'; '.join(p[:4])}{' ...' if len(p) > 4 else ''}"


def load_state(model: HeightFormer, sd: dict, origin: str) -> None:
    """Strict load with messages naming missing, unexpected and misshapen keys."""
    cfg = model.cfg
    sd = {k: v for k, v in sd.items() if not k.endswith("num_batches_tracked")}
    if "backbone.frustum" in sd:
        want = tuple(model.backbone.frustum.shape)
        if tuple(sd["backbone.frustum"].shape) != want:
            raise WeightsError(
                f"{origin}: frustum {tuple(sd['backbone.frustum'].shape)} does not match config "
                f"{cfg['name']!r} {want} (image size, downsample or height bins differ)"
            )
    if "backbone.voxel_num" in sd:
        got = [int(v) for v in sd["backbone.voxel_num"].tolist()]
        if got != list(model.backbone.voxel_num):
            raise WeightsError(
                f"{origin}: voxel grid {got} does not match config {cfg['name']!r} {list(model.backbone.voxel_num)}"
            )
    sd = {k: v for k, v in sd.items() if k not in BEVHEIGHT_DERIVED}
    own = {k: v for k, v in model.state_dict().items() if not k.endswith("num_batches_tracked")}
    missing = [k for k in own if k not in sd]
    unexpected = [k for k in sd if k not in own]
    bad = [
        f"{k}: checkpoint {tuple(sd[k].shape)} vs model {tuple(own[k].shape)}"
        for k in own
        if k in sd and tuple(sd[k].shape) != tuple(own[k].shape)
    ]
    msgs = []
    if missing:
        msgs.append(f"{len(missing)} missing key(s): {', '.join(missing[:8])}{' ...' if len(missing) > 8 else ''}")
    if unexpected:
        msgs.append(
            f"{len(unexpected)} unexpected key(s): {', '.join(unexpected[:8])}{' ...' if len(unexpected) > 8 else ''}"
        )
    if bad:
        msgs.append(f"{len(bad)} misshapen tensor(s): {'; '.join(bad[:8])}")
    if msgs:
        raise WeightsError(f"{origin} does not fit config {cfg['name']!r}: " + " | ".join(msgs))
    # strict=False only tolerates the BN step counters, already checked above
    model.load_state_dict({k: v.float() if v.is_floating_point() else v for k, v in sd.items()}, strict=False)


def save_checkpoint(model: HeightFormer, path) -> None:
    torch.save({"format": CHECKPOINT_FORMAT, "version": 1, "config": model.cfg, "state_dict": model.state_dict()}, path)


# ---------------------------------------------------------------- export / import


def export(model: HeightFormer, out_dir, source: dict | None = None, onnx: bool = False) -> dict:
    """Fold BN and write manifest.json + model.safetensors atomically (temp dir, then rename);
    with `onnx`, also model.onnx of the same folded weights (the engine's second backend)."""
    out_dir = Path(out_dir)
    folded = fold_bn_(copy.deepcopy(model).eval())
    layers = layer_entries(folded)
    sd = {
        k: v.detach().float().contiguous()
        for k, v in folded.state_dict().items()
        if not k.endswith("num_batches_tracked")
    }
    manifest = {
        "format": MANIFEST_FORMAT,
        "format_version": MANIFEST_VERSION,
        "name": model.cfg["name"],
        "dtype": "f32",
        "source": source or {"kind": "in-memory"},
        "config": model.cfg,
        "stages": stage_names(model.cfg),
        "num_tensors": len(sd),
        "num_parameters": int(sum(v.numel() for v in sd.values())),
        "layers": layers,
    }
    out_dir.parent.mkdir(parents=True, exist_ok=True)
    tmp = Path(tempfile.mkdtemp(prefix=".tmp-export-", dir=out_dir.parent))
    try:
        save_file(sd, str(tmp / "model.safetensors"), metadata={"format": MANIFEST_FORMAT, "name": model.cfg["name"]})
        (tmp / "manifest.json").write_text(json.dumps(manifest, indent=1) + "\n")
        files = ["model.safetensors", "manifest.json"]
        if onnx:
            from .onnx_export import export_onnx  # here: it imports this module

            export_onnx(folded, tmp / "model.onnx")
            files.append("model.onnx")
        out_dir.mkdir(parents=True, exist_ok=True)
        stale = out_dir / "model.onnx"
        if not onnx and stale.exists():
            # An ONNX file of other weights must not sit beside these.
            stale.unlink()
        for f in files:
            os.replace(tmp / f, out_dir / f)
    finally:
        for f in tmp.iterdir():
            f.unlink()
        tmp.rmdir()
    return manifest


def load_export(weights_dir) -> HeightFormer:
    """Rebuild a (BN-folded) PyTorch model from an export alone, checking every tensor
    against the manifest."""
    d = Path(weights_dir)
    mpath, wpath = d / "manifest.json", d / "model.safetensors"
    for p in (mpath, wpath):
        if not p.is_file():
            raise WeightsError(f"{p}: not found")
    try:
        manifest = json.loads(mpath.read_text())
    except json.JSONDecodeError as e:
        raise WeightsError(f"{mpath}: not valid JSON ({e})") from None
    if manifest.get("format") != MANIFEST_FORMAT:
        raise WeightsError(f"{mpath}: format is {manifest.get('format')!r}, expected {MANIFEST_FORMAT!r}")
    if manifest.get("format_version") != MANIFEST_VERSION:
        raise WeightsError(f"{mpath}: format_version {manifest.get('format_version')} unsupported")
    try:
        cfg = manifest["config"]
        configs.validate(cfg)
    except (KeyError, configs.ConfigError) as e:
        raise WeightsError(f"{mpath}: bad config: {e}") from None
    tensors = load_file(str(wpath))
    for e in manifest["layers"]:
        for role, t in e["tensors"].items():
            if t["key"] not in tensors:
                raise WeightsError(f"{wpath}: layer {e['name']} ({e['op']}) lacks tensor {t['key']!r} ({role})")
            got = list(tensors[t["key"]].shape)
            if got != t["shape"]:
                raise WeightsError(
                    f"{wpath}: layer {e['name']} tensor {t['key']} has shape {got}, manifest says {t['shape']}"
                )
            if tensors[t["key"]].dtype != torch.float32:
                raise WeightsError(
                    f"{wpath}: layer {e['name']} tensor {t['key']} is {tensors[t['key']].dtype}, not f32"
                )
    model = fold_bn_(HeightFormer(cfg)).eval()
    load_state(model, tensors, str(wpath))
    return model


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(
        prog="python -m heightformer_ref.export",
        description=__doc__,
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    src = ap.add_mutually_exclusive_group(required=True)
    src.add_argument("--checkpoint", help="our .pt, a BEVHeight Lightning .ckpt, or a state dict")
    src.add_argument("--random", action="store_true", help="random weights (for tests and demos)")
    ap.add_argument("--config", help="config name (required unless the checkpoint carries one)")
    ap.add_argument("--name", help="model name in the manifest (default: the config name)")
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument(
        "--calibrate",
        metavar="ROOT",
        help="with --random: trained-like statistics (BN, residual scale, head outputs) from frames of this root",
    )
    ap.add_argument("--calibrate-frames", type=int, default=4, metavar="N", help="frames for --calibrate (one batch)")
    ap.add_argument("--threads", type=int, default=2)
    ap.add_argument("--allow-pickle", action="store_true", help="let torch.load unpickle arbitrary objects")
    ap.add_argument("--out", required=True, help="output folder, e.g. weights/tiny")
    ap.add_argument(
        "--no-onnx", action="store_true", help="skip model.onnx (the onnxruntime backend's graph of the same weights)"
    )
    a = ap.parse_args(argv)
    torch.set_num_threads(a.threads)
    try:
        if a.calibrate and not a.random:
            raise WeightsError("--calibrate calibrates random weights: it needs --random")
        if a.random:
            if not a.config:
                raise WeightsError("--random needs --config")
            model = randomize_(build(a.config), a.seed)
            source = {"kind": "random", "seed": a.seed}
            if a.calibrate:
                from . import bn_calibration as bnc  # here: it imports this module

                desc, image, mats = bnc.load_frames(a.calibrate, model.cfg, a.calibrate_frames)
                source["bn_calibration"] = {**desc, **bnc.calibrate_(model, image, mats)}
                print(f"BatchNorm statistics from {len(desc['frames'])} {desc['layout']} frames of {a.calibrate}")
        else:
            sd, ckpt_cfg, kind = read_checkpoint(a.checkpoint, a.allow_pickle)
            cfg = configs.get_config(a.config) if a.config else ckpt_cfg
            if cfg is None:
                # Known layouts are recognised from their own shapes and derived buffers.
                fits = fitting_configs(sd)
                if not fits:
                    near, why = closest_config(sd)
                    raise WeightsError(
                        f"{a.checkpoint}: a {kind} checkpoint that fits none of the known configs; the closest, "
                        f"{near}, differs in {why}"
                    )
                if len(fits) > 1:
                    raise WeightsError(
                        f"{a.checkpoint}: a {kind} checkpoint carries no config and fits several "
                        f"({', '.join(fits)}); pass --config"
                    )
                cfg = configs.get_config(fits[0])
                print(f"{a.checkpoint}: config {fits[0]} (recognised from its shapes)")
            model = build(cfg)
            try:
                load_state(model, sd, a.checkpoint)
            except WeightsError as e:
                fits = [n for n in fitting_configs(sd) if n != cfg.get("name")]
                hint = f"; it fits config {' or '.join(fits)} (--config {fits[0]})" if fits else ""
                raise WeightsError(f"{e}{hint}") from None
            source = {"kind": kind, "checkpoint": str(a.checkpoint), "sha256": _sha256(Path(a.checkpoint))}
        if a.name:
            model.cfg = dict(model.cfg, name=a.name)
        m = export(model, a.out, source, onnx=not a.no_onnx)
    except (WeightsError, configs.ConfigError, CalibError, ImageError) as e:
        print(f"error: {e}", file=sys.stderr)
        return 2
    print(
        f"wrote {a.out}/manifest.json, model.safetensors{'' if a.no_onnx else ' and model.onnx'}: "
        f"{len(m['layers'])} layers, "
        f"{m['num_parameters']} parameters"
    )
    return 0


if __name__ == "__main__":
    sys.exit(main())
