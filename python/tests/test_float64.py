"""`dump --float64`: the same reference run in float64, the yardstick of float32 rounding."""

import json

import torch
from conftest import HERE
from safetensors.torch import load_file

from heightformer_ref import dump, export, precision
from heightformer_ref.calib import synthetic_camera

DAIR = HERE / "fixtures" / "dair"


def test_float64_dump_is_the_same_run_in_float64(micro_exports, tmp_path):
    _, wdir = micro_exports("micro_basic")  # DCN, ASPP, DMSC and VPF: every op family
    args = ["--weights", str(wdir), "--dair-intrinsic", str(DAIR / "camera_intrinsic.json")]
    args += ["--dair-extrinsic", str(DAIR / "virtuallidar_to_camera.json")]
    assert dump.main([*args, "--out", str(tmp_path / "plain.safetensors")]) == 0
    assert dump.main([*args, "--float64", "--out", str(tmp_path / "d.safetensors")]) == 0

    # the float32 dump is what it is without the flag, byte for byte
    assert (tmp_path / "d.safetensors").read_bytes() == (tmp_path / "plain.safetensors").read_bytes()
    assert "float64" not in json.loads((tmp_path / "plain.json").read_text())
    assert not (tmp_path / "plain.f64.safetensors").exists()
    meta = json.loads((tmp_path / "d.json").read_text())
    assert meta["float64"] == "d.f64.safetensors"

    f32 = load_file(str(tmp_path / "d.safetensors"))
    f64 = load_file(str(tmp_path / meta["float64"]))
    assert set(f64) == set(f32) == set(meta["stages"])
    for k, a in f32.items():
        b = f64[k]
        assert a.dtype == torch.float32 and b.dtype == torch.float64, k
        assert a.shape == b.shape, k
        err = dump.rel_l2(a, b)
        # float32 rounding, carried through a few dozen layers of a random micro model
        assert err < 1e-4, f"{k}: float32 vs float64 relative L2 {err:.2e}"
        # ... but not zero: the float64 run really computed in float64, and not from
        # float32 intermediates upcast (those would all be float32-representable)
        assert (a.double() != b).any(), k
        assert (b.float().double() != b).any(), k


def test_precision_profile_of_the_height_net(micro_exports, capsys):
    _, wdir = micro_exports("micro_basic")
    assert precision.main(["--weights", str(wdir), "--synthetic-camera"]) == 0
    table = capsys.readouterr().out
    assert "DeformConv2dPack" in table and "height_layer" in table
    rows = precision.profile(
        export.load_export(wdir), dump.synthetic_image(), synthetic_camera(), "backbone.height_net"
    )
    names = [r["name"] for r in rows]
    assert names[-1] == "backbone.height_net" and "backbone.height_net.height_conv.2.conv_offset" in names
    for r in rows:
        assert 0 < r["out"] < 1e-4 and 0 < r["own"] < 1e-4 and r["rms"] > 0, r
    assert precision.main(["--weights", str(wdir), "--synthetic-camera", "--under", "nothing"]) == 2
    assert "no module named nothing" in capsys.readouterr().err
