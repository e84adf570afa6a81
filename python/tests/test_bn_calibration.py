"""`export --random --calibrate ROOT`: BN statistics of random weights measured on real frames."""

import json

import pytest
import torch
from conftest import HERE
from torch import nn

from heightformer_ref import bn_calibration as bnc
from heightformer_ref import export, model
from heightformer_ref.backbone import BasicBlock, Bottleneck

SAMPLES = HERE.parents[1] / "samples"


def rel(a, b):
    return ((a - b).norm() / b.norm().clamp_min(1e-30)).item()


def test_calibrated_bn_outputs_have_mean_beta_and_std_gamma(tmp_path):
    root = SAMPLES / "dair"
    args = ["--random", "--config", "micro_basic", "--seed", "3", "--calibrate", str(root), "--calibrate-frames", "4"]
    assert export.main([*args, "--out", str(tmp_path / "w")]) == 0
    man = json.loads((tmp_path / "w" / "manifest.json").read_text())
    ids = ["100000", "100001", "100002", "100003"]
    assert man["source"] == {
        "kind": "random",
        "seed": 3,
        "bn_calibration": {
            "root": str(root),
            "layout": "dair-v2x-i",
            "frames": ids,
            "residual_scale": bnc.RESIDUAL_SCALE,
            "heatmap_positives_per_frame": bnc.HEATMAP_POSITIVES,
        },
    }

    # the same calibration in the library, to look at the unfolded model
    m = model.randomize_(model.build("micro_basic"), 3)
    desc, image, mats = bnc.load_frames(root, m.cfg, 4)
    assert desc["frames"] == ids and image.shape[0] == 4
    bnc.calibrate_(m, image, mats)
    outs = {}
    bns = {n: b for n, b in m.named_modules() if isinstance(b, (nn.BatchNorm1d, nn.BatchNorm2d))}
    for n, b in bns.items():
        b.register_forward_hook(lambda _m, _i, o, n=n: outs.__setitem__(n, o))
    with torch.no_grad():
        want = m(image, mats)
    assert set(outs) == set(bns)
    for n, b in bns.items():
        o = outs[n]
        if isinstance(b, nn.BatchNorm1d):  # the camera vector: centred on the frames' mean
            torch.testing.assert_close(o.mean(0), b.bias, rtol=0, atol=1e-4, msg=n)
            continue
        mean, std = o.mean((0, 2, 3)), o.std((0, 2, 3), unbiased=False)
        torch.testing.assert_close(mean, b.bias, rtol=0, atol=1e-4, msg=n)
        # std = gamma, but for eps: a channel whose variance is not far above eps (the ASPP's
        # image-pool branch sees one value per frame) comes out a little below gamma
        want_std = b.weight * (b.running_var / (b.running_var + b.eps)).sqrt()
        torch.testing.assert_close(std, want_std, rtol=1e-3, atol=1e-5, msg=n)
        assert ((std - b.weight).abs() < 0.05 * b.weight).all(), n
    # no activation drifts away from unit scale through the network
    for k, v in want[0].items():
        assert 1e-2 < v.std() < 1e2, k

    # the export is that model, BN folded: two float32 computations of it, each about 1e-5
    # (relative L2) from a float64 run at the head outputs of this calibrated model
    got = export.load_export(tmp_path / "w")
    with torch.no_grad():
        got = got(image, mats)
    for w, g in zip(want, got):
        for k in w:
            assert rel(g[k], w[k]) < 5e-5, k


def test_calibration_gives_trained_like_residuals_and_head_outputs():
    m = model.randomize_(model.build("micro_bottleneck"), 5)
    gammas = {n: b.weight.clone() for n, b in m.named_modules() if isinstance(b, nn.BatchNorm2d)}
    _, image, mats = bnc.load_frames(SAMPLES / "dair", m.cfg, 2)
    assert bnc.calibrate_(m, image, mats) == {
        "residual_scale": bnc.RESIDUAL_SCALE,
        "heatmap_positives_per_frame": bnc.HEATMAP_POSITIVES,
    }
    # each residual branch's last BN scaled, every other BN as randomised
    last = {
        f"{n}.{'bn3' if isinstance(b, Bottleneck) else 'bn2'}"
        for n, b in m.named_modules()
        if isinstance(b, (Bottleneck, BasicBlock))
    }
    assert any(".layer1.0.bn3" in n for n in last) and any("height_net" in n and n.endswith("bn2") for n in last)
    for n, b in m.named_modules():
        if isinstance(b, nn.BatchNorm2d):
            want = gammas[n] * (bnc.RESIDUAL_SCALE if n in last else 1.0)
            torch.testing.assert_close(b.weight, want, rtol=0, atol=0, msg=n)

    with torch.no_grad():
        outs = m(image, mats)
    thr = m.cfg["coder"]["score_threshold"]
    for t, task in enumerate(outs):
        heat = task["heatmap"]
        # exactly HEATMAP_POSITIVES cells per frame and class above the score threshold
        above = (heat.sigmoid() > thr).sum((0, 2, 3))
        assert above.tolist() == [bnc.HEATMAP_POSITIVES * image.shape[0]] * heat.shape[1], t
        for name, (low, high) in bnc.HEAD_OUTPUTS.items():
            if name in task:
                v = task[name].transpose(0, 1).reshape(task[name].shape[1], -1)
                torch.testing.assert_close(v.min(1).values, torch.full_like(v[:, 0], low), rtol=0, atol=1e-4)
                torch.testing.assert_close(v.max(1).values, torch.full_like(v[:, 0], high), rtol=0, atol=1e-4)
    with pytest.raises(export.WeightsError, match="cells per frame"):
        bnc.calibrate_head_(m, image, mats, 10**9)


def test_rope3d_layout_and_bad_roots(tmp_path, capsys):
    layout, frames = bnc.find_frames(SAMPLES / "rope3d")  # frames in validation/
    assert layout == "rope3d" and [f[0] for f in frames] == ["100000", "100001", "100002", "100003"]
    m = model.randomize_(model.build("micro_plain"), 0)
    desc, image, mats = bnc.load_frames(SAMPLES / "rope3d", m.cfg, 2)
    assert desc["frames"] == ["100000", "100001"] and mats["camera_vector"].shape == (2, 27)
    bnc.calibrate_bn_(m, image, mats)
    assert torch.isfinite(m.backbone.height_net.bn.running_var).all()

    out = ["--out", str(tmp_path / "w")]
    assert (
        export.main(["--config", "micro_plain", "--checkpoint", "x.pt", "--calibrate", str(SAMPLES / "dair"), *out])
        == 2
    )
    assert "needs --random" in capsys.readouterr().err
    assert export.main(["--random", "--config", "micro_plain", "--calibrate", str(tmp_path), *out]) == 2
    assert "no frames with an image and calibration" in capsys.readouterr().err
    with pytest.raises(export.WeightsError, match="at least one frame"):
        bnc.load_frames(SAMPLES / "dair", m.cfg, 0)
    assert not (tmp_path / "w").exists()
