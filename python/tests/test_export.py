import json

import pytest
import torch
from safetensors.torch import load_file, save_file

from heightformer_ref import configs, export, model
from heightformer_ref.calib import synthetic_camera
from heightformer_ref.model import HeightFormer


def inputs(cfg, seed=1):
    H, W = cfg["image"]["height"], cfg["image"]["width"]
    return (
        torch.randn(1, 3, H, W, generator=torch.Generator().manual_seed(seed)),
        synthetic_camera().with_resize(H, W).mats(),
    )


def rel(a, b):
    return ((a - b).norm() / b.norm().clamp_min(1e-30)).item()


@pytest.mark.parametrize("name", ["micro_basic", "micro_bottleneck", "micro_bevheight", "micro_plain"])
def test_rebuild_from_export_reproduces_outputs(micro_exports, name):
    original, wdir = micro_exports(name)
    rebuilt = export.load_export(wdir)
    img, mats = inputs(original.cfg)
    a, b = {}, {}
    with torch.no_grad():
        original.detect(img, mats, a)
        rebuilt.detect(img, mats, b)
    for k in a:
        if k != "boxes":
            assert rel(b[k], a[k]) < 1e-5, k
    torch.testing.assert_close(b["boxes"], a["boxes"], rtol=1e-4, atol=1e-4)


def test_manifest_describes_every_tensor(micro_exports):
    _, wdir = micro_exports("micro_basic")
    man = json.loads((wdir / "manifest.json").read_text())
    tensors = load_file(str(wdir / "model.safetensors"))
    keys = {t["key"] for e in man["layers"] for t in e["tensors"].values()}
    assert keys == set(tensors)
    ops = {e["op"] for e in man["layers"]}
    assert {
        "conv2d",
        "conv_transpose2d",
        "linear",
        "layer_norm",
        "batch_norm1d",
        "deform_conv2d",
        "position_embedding",
        "sine_position_encoding",
    } <= ops
    assert not any(k.split(".")[-2].startswith("bn") and "height_net.bn" not in k for k in tensors)
    conv1 = next(e for e in man["layers"] if e["name"] == "backbone.img_backbone.conv1")
    assert conv1["folded_bn"] and conv1["bn"] == "backbone.img_backbone.bn1" and conv1["activation"] == "relu"
    for key in ("image", "backbone", "neck", "height_bins", "voxel", "dmsc", "vpf", "head", "coder", "nms"):
        assert key in man["config"]
    assert man["stages"][0] == "input" and man["stages"][-1] == "boxes"


def bevheight_lightning_ckpt(m: HeightFormer, path):
    """A checkpoint in BEVHeight's Lightning layout, with the buffers it saves."""
    torch.save(export.bevheight_checkpoint(m), path)


def test_bevheight_lightning_checkpoint_exports(tmp_path):
    m = model.randomize_(model.build("micro_bevheight"), 3)
    bevheight_lightning_ckpt(m, tmp_path / "epoch=3.ckpt")
    rc = export.main(
        ["--checkpoint", str(tmp_path / "epoch=3.ckpt"), "--config", "micro_bevheight", "--out", str(tmp_path / "w")]
    )
    assert rc == 0
    man = json.loads((tmp_path / "w" / "manifest.json").read_text())
    assert man["source"]["kind"] == "bevheight_lightning"
    rebuilt = export.load_export(tmp_path / "w")
    img, mats = inputs(m.cfg)
    with torch.no_grad():
        a, b = m(img, mats), rebuilt(img, mats)
    assert rel(b[0]["heatmap"], a[0]["heatmap"]) < 1e-5


def test_our_checkpoint_carries_its_config(tmp_path):
    m = model.randomize_(model.build("micro_dmsc"), 4)
    export.save_checkpoint(m, tmp_path / "m.pt")
    assert export.main(["--checkpoint", str(tmp_path / "m.pt"), "--out", str(tmp_path / "w")]) == 0
    assert json.loads((tmp_path / "w" / "manifest.json").read_text())["name"] == "micro_dmsc"


def test_bn_folding_matches_unfolded():
    import copy

    m = model.randomize_(model.build("micro_r34"), 5)
    f = export.fold_bn_(copy.deepcopy(m))
    img, mats = inputs(m.cfg)
    with torch.no_grad():
        assert rel(f(img, mats)[1]["dim"], m(img, mats)[1]["dim"]) < 1e-5


# ------------------------------------------------------------------ bad input


def test_missing_and_misshapen_keys_are_named(tmp_path):
    m = model.randomize_(model.build("micro_basic"))
    sd = m.state_dict()
    sd.pop("head.shared_conv.conv.weight")
    sd["backbone.img_neck.deblocks.1.0.weight"] = torch.zeros(3, 3)
    sd["bogus.weight"] = torch.zeros(1)
    torch.save({"state_dict": sd}, tmp_path / "bad.pth")
    with pytest.raises(export.WeightsError) as e:
        export.load_state(model.build("micro_basic"), export.read_checkpoint(tmp_path / "bad.pth")[0], "bad.pth")
    msg = str(e.value)
    assert "head.shared_conv.conv.weight" in msg and "bogus.weight" in msg
    assert "backbone.img_neck.deblocks.1.0.weight: checkpoint (3, 3)" in msg


def test_wrong_config_for_checkpoint(tmp_path, capsys):
    m = model.randomize_(model.build("micro_bevheight"))
    bevheight_lightning_ckpt(m, tmp_path / "x.ckpt")
    assert (
        export.main(["--checkpoint", str(tmp_path / "x.ckpt"), "--config", "micro_basic", "--out", str(tmp_path / "w")])
        == 2
    )
    assert "does not fit config 'micro_basic'" in capsys.readouterr().err
    assert not (tmp_path / "w" / "manifest.json").exists()


def test_bad_cli_inputs(tmp_path, capsys):
    assert export.main(["--checkpoint", str(tmp_path / "none.ckpt"), "--config", "tiny", "--out", str(tmp_path)]) == 2
    assert "none.ckpt: checkpoint not found" in capsys.readouterr().err
    assert export.main(["--random", "--config", "nope", "--out", str(tmp_path / "w")]) == 2
    assert "unknown config 'nope'" in capsys.readouterr().err
    (tmp_path / "junk.ckpt").write_bytes(b"not a checkpoint")
    assert export.main(["--checkpoint", str(tmp_path / "junk.ckpt"), "--config", "tiny", "--out", str(tmp_path)]) == 2
    assert "junk.ckpt: cannot read checkpoint" in capsys.readouterr().err


def test_bad_checkpoints_are_named(tmp_path, capsys):
    """Unknown layout, truncated file, one misshapen tensor: each refused, naming the
    file and (where there is one) the key."""
    main = export.main
    out = str(tmp_path / "w")
    m = model.randomize_(model.build("micro_bevheight"))
    good = tmp_path / "good.ckpt"
    bevheight_lightning_ckpt(m, good)
    # Unknown layout: a dict that is neither a state dict nor a known checkpoint.
    torch.save({"weights": {"a": 1}, "meta": "x"}, tmp_path / "odd.ckpt")
    assert main(["--checkpoint", str(tmp_path / "odd.ckpt"), "--out", out]) == 2
    err = capsys.readouterr().err
    assert "odd.ckpt: no 'state_dict' in checkpoint (keys: ['meta', 'weights'])" in err, err
    # A state dict of some other network: the closest config and what differs.
    torch.save({"encoder.layer.weight": torch.zeros(2, 2)}, tmp_path / "other.pth")
    assert main(["--checkpoint", str(tmp_path / "other.pth"), "--out", out]) == 2
    err = capsys.readouterr().err
    assert (
        "other.pth: a state_dict checkpoint that fits none of the known configs" in err
        and "unexpected encoder.layer.weight" in err
    )
    # Truncated: the first half of a good checkpoint.
    data = good.read_bytes()
    (tmp_path / "cut.ckpt").write_bytes(data[: len(data) // 2])
    assert main(["--checkpoint", str(tmp_path / "cut.ckpt"), "--config", "micro_bevheight", "--out", out]) == 2
    assert "cut.ckpt: cannot read checkpoint" in capsys.readouterr().err
    # One tensor of the wrong shape, with and without --config: the key is named.
    ck = torch.load(good, weights_only=True)
    key = "model.head.shared_conv.conv.weight"
    ck["state_dict"][key] = torch.zeros(3, 3, 1, 1)
    torch.save(ck, tmp_path / "shape.ckpt")
    assert main(["--checkpoint", str(tmp_path / "shape.ckpt"), "--config", "micro_bevheight", "--out", out]) == 2
    err = capsys.readouterr().err
    assert "head.shared_conv.conv.weight: checkpoint (3, 3, 1, 1) vs model" in err, err
    big = tmp_path / "big_shape.ckpt"
    sd = _lightning_checkpoint("bevheight_r50_dair_102", None)
    sd = {k: torch.zeros(v.shape, dtype=v.dtype) if v.is_meta else v for k, v in sd.items()}
    sd["head.shared_conv.conv.weight"] = torch.zeros(3, 3, 1, 1)
    torch.save({"state_dict": {f"model.{k}": v for k, v in sd.items()}}, big)
    assert main(["--checkpoint", str(big), "--out", out]) == 2
    err = capsys.readouterr().err
    assert "closest, bevheight_r50_dair_102, differs in 1 problem(s): head.shared_conv.conv.weight: checkpoint" in err
    assert not (tmp_path / "w").exists()


def test_load_export_refuses_tampered_tensors(micro_exports, tmp_path):
    import shutil

    _, wdir = micro_exports("micro_plain")
    bad = tmp_path / "w"
    shutil.copytree(wdir, bad)
    t = load_file(str(bad / "model.safetensors"))
    t["head.task_heads.0.reg.1.weight"] = torch.zeros(1, 2, 3, 3)
    del t["backbone.height_net.context_conv.bias"]
    save_file(t, str(bad / "model.safetensors"))
    with pytest.raises(
        export.WeightsError, match="layer backbone.height_net.context_conv .*lacks tensor|head.task_heads.0.reg.1"
    ):
        export.load_export(bad)
    with pytest.raises(export.WeightsError, match="manifest.json: not found"):
        export.load_export(tmp_path / "nothing")


def _lightning_checkpoint(name: str, path, materialise: bool = False) -> dict:
    """A checkpoint in BEVHeight's Lightning layout (`model.*` keys, derived buffers kept)
    for config `name`; zero tensors when written to disk, meta tensors otherwise."""
    with torch.device("meta"):
        m = HeightFormer(configs.get_config(name))
    sd = dict(m.state_dict())
    sd["backbone.frustum"] = torch.empty(tuple(m.backbone.frustum.shape), device="meta")
    sd["backbone.voxel_num"] = torch.tensor(list(m.backbone.voxel_num))
    if materialise:
        sd = {k: torch.zeros(v.shape, dtype=v.dtype) if v.is_meta else v for k, v in sd.items()}
        torch.save({"state_dict": {f"model.{k}": v for k, v in sd.items()}}, path)
    return sd


def test_height_net_keys_and_shapes_are_bevheights():
    """The names and shapes BEVHeight's own modules give its height net, for its r50 102.4 m
    experiment, computed from the upstream definitions (ADLab-AutoDrive/BEVHeight at dfc9cba,
    layers/backbones/lss_fpn.py): HeightNet 161-204 (reduce_conv Sequential(Conv2d, BN, ReLU);
    bn = BatchNorm1d(27); height_mlp/context_mlp = Mlp(27, mid, mid), fc1/fc2 at 131-134;
    SELayer conv_reduce/conv_expand at 149-151; height_conv = 3 BasicBlocks, ASPP, mmcv DCN with
    groups=4 and its conv_offset of 2*3*3 channels; height_layer), ASPP 54-90 (aspp1..4
    atrous_conv, global_avg_pool Sequential(pool, Conv2d, BN, ReLU), conv1 over 5*mid), the
    module names img_backbone / img_neck / height_net at 294-296; the sizes from
    exps/dair-v2x/bev_height_lss_r50_864_1536_128x128_102.py 36-40 and 59-60 (d_bound 90 bins,
    output_channels 80, in_channels = mid_channels = 512)."""
    mid, ctx, bins = 512, 80, 90
    want = {
        "backbone.height_net.reduce_conv.0.weight": (mid, 512, 3, 3),
        "backbone.height_net.reduce_conv.1.running_var": (mid,),
        "backbone.height_net.bn.running_mean": (27,),
        "backbone.height_net.height_mlp.fc1.weight": (mid, 27),
        "backbone.height_net.context_mlp.fc2.weight": (mid, mid),
        "backbone.height_net.height_se.conv_reduce.weight": (mid, mid, 1, 1),
        "backbone.height_net.context_se.conv_expand.bias": (mid,),
        "backbone.height_net.height_conv.2.conv2.weight": (mid, mid, 3, 3),
        "backbone.height_net.height_conv.3.aspp4.atrous_conv.weight": (mid, mid, 3, 3),
        "backbone.height_net.height_conv.3.global_avg_pool.1.weight": (mid, mid, 1, 1),
        "backbone.height_net.height_conv.3.conv1.weight": (mid, 5 * mid, 1, 1),
        "backbone.height_net.height_conv.3.bn1.weight": (mid,),
        "backbone.height_net.height_conv.4.conv_offset.weight": (2 * 3 * 3, mid, 3, 3),
        "backbone.height_net.height_conv.4.weight": (mid, mid // 4, 3, 3),
        "backbone.height_net.height_layer.weight": (bins, mid, 1, 1),
        "backbone.height_net.context_conv.weight": (ctx, mid, 1, 1),
    }
    with torch.device("meta"):
        sd = HeightFormer(configs.get_config("bevheight_r50_dair_102")).state_dict()
    assert {k: tuple(sd[k].shape) if k in sd else None for k in want} == want
    assert {k.split(".")[1] for k in sd if k.startswith("backbone.")} == {"img_backbone", "img_neck", "height_net"}
    # models/bev_height.py 21-22 (backbone, head); layers/heads/bev_height_head.py 75-77 (trunk, neck)
    assert {".".join(k.split(".")[:2]) for k in sd if k.startswith("head.")} >= {"head.trunk", "head.neck"}


def test_export_recognises_every_bevheight_and_heightformer_config_from_its_shapes():
    names = [
        n
        for n in configs.CONFIGS
        if (n.startswith("bevheight_") or n.startswith("heightformer_")) and n not in export.CONFIG_ALIASES
    ]
    assert len(names) == 10
    for n in names:
        assert export.fitting_configs(_lightning_checkpoint(n, None)) == [n], n


def test_export_names_the_config_a_checkpoint_fits(tmp_path, capsys):
    main = export.main
    ckpt = tmp_path / "r50_102.ckpt"
    _lightning_checkpoint("bevheight_r50_dair_102", ckpt, materialise=True)
    assert main(["--checkpoint", str(ckpt), "--config", "bevheight_r50_dair_140", "--out", str(tmp_path / "w")]) == 2
    err = capsys.readouterr().err
    assert "voxel grid [128, 128, 1]" in err and "--config bevheight_r50_dair_102" in err, err
    # Without --config the checkpoint's own shapes pick it.
    assert main(["--checkpoint", str(ckpt), "--out", str(tmp_path / "w")]) == 0
    assert "config bevheight_r50_dair_102 (recognised from its shapes)" in capsys.readouterr().out
    assert json.loads((tmp_path / "w" / "manifest.json").read_text())["config"]["name"] == "bevheight_r50_dair_102"
