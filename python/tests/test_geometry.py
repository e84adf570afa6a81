"""Calibration, virtual frame, lift and voxel pooling."""

import json
import math

import numpy as np
import pytest
import torch
from conftest import ROPE3D

from heightformer_ref import calib, configs
from heightformer_ref.lift import create_frustum, get_geometry, height_bins, inverse4x4, pixel_positions
from heightformer_ref.voxel_pool import grid_params, voxel_pool


def rope3d_labels():
    out = []
    for line in (ROPE3D / "label_2.txt").read_text().splitlines():
        f = line.split()
        loc = np.array([float(v) for v in f[11:14]])
        dims = [float(v) for v in f[8:11]]
        if sum(dims) > 0:
            out.append((f[0], loc))
    return out


def lift_pixels(cam, cfg, uv_src, heights):
    """Lift source-image pixels at given heights through the network's ida and get_geometry."""
    net = cam.with_resize(cfg["image"]["height"], cfg["image"]["width"])
    mats = net.mats()
    uv = (net.ida[:2, :2] @ uv_src.T).T + net.ida[:2, 3]
    fr = torch.tensor(np.concatenate([uv, heights[:, None], np.ones((len(uv), 1))], 1), dtype=torch.float32).view(
        1, 1, -1, 4
    )
    return get_geometry(fr, mats)[0, 0, 0].double().numpy()


def test_rope3d_lift_returns_labelled_positions():
    """Each labelled box's bottom centre, projected to its pixel and lifted at its own height
    above the reference plane, comes back at its labelled 3D position (ego frame) within 1 cm."""
    cam = calib.load_rope3d(ROPE3D / "calib.txt", ROPE3D / "denorm.txt")
    cfg = configs.get_config("bevheight_r101_dair")
    labels = rope3d_labels()
    assert len(labels) == 44
    X = np.stack([loc for _, loc in labels])
    uvw = X @ cam.K.T
    uv = uvw[:, :2] / uvw[:, 2:]
    n = cam.denorm[:3] / np.linalg.norm(cam.denorm[:3])
    h = X @ n + cam.reference_height  # height above the plane (labels sit within ~0.4 m of it)
    got = lift_pixels(cam, cfg, uv, h)
    want = (cam.sensor2ego @ np.concatenate([X, np.ones((len(X), 1))], 1).T).T[:, :3]
    err = np.linalg.norm(got - want, axis=1)
    assert err.max() < 0.01, f"max lift error {err.max():.4f} m"
    # at height 0 the lift lands on the ground plane (ego z = 0) on the same pixel ray
    g0 = lift_pixels(cam, cfg, uv, np.zeros(len(uv)))
    assert np.abs(g0[:, 2]).max() < 1e-3
    cam_pts = (np.linalg.inv(cam.sensor2ego) @ np.concatenate([g0, np.ones((len(g0), 1))], 1).T).T[:, :3]
    reproj = cam_pts @ cam.K.T
    np.testing.assert_allclose(reproj[:, :2] / reproj[:, 2:], uv, atol=0.05)


def test_virtual_frame_and_reference_height():
    cam = calib.load_rope3d(ROPE3D / "calib.txt", ROPE3D / "denorm.txt")
    n = cam.denorm[:3] / np.linalg.norm(cam.denorm[:3])
    R = cam.sensor2virtual[:3, :3]
    np.testing.assert_allclose(R @ -n, [0, 1, 0], atol=1e-12)
    np.testing.assert_allclose(R @ R.T, np.eye(3), atol=1e-12)
    assert cam.reference_height == pytest.approx(7.0043797, abs=1e-6)
    # ego frame: z up, origin on the ground below the camera
    np.testing.assert_allclose(cam.sensor2ego[:3, :3] @ n, [0, 0, 1], atol=1e-9)
    assert cam.sensor2ego[2, 3] == pytest.approx(cam.reference_height)


def test_dair_calibration(tmp_path):
    cam0 = calib.synthetic_camera(pitch_deg=9.0, height=5.5)
    lidar2cam = np.linalg.inv(cam0.sensor2ego)
    (tmp_path / "K.json").write_text(json.dumps({"cam_K": cam0.K.ravel().tolist(), "cam_D": [0] * 5}))
    (tmp_path / "E.json").write_text(
        json.dumps({"rotation": lidar2cam[:3, :3].tolist(), "translation": [[v] for v in lidar2cam[:3, 3]]})
    )
    cam = calib.load_dair(tmp_path / "K.json", tmp_path / "E.json")
    np.testing.assert_allclose(cam.sensor2ego, cam0.sensor2ego, atol=1e-12)
    assert cam.reference_height == pytest.approx(5.5)
    v = cam.with_resize(864, 1536).mats()["camera_vector"][0]
    assert v.shape == (27,)
    assert v[0].item() == pytest.approx(2000.0) and v[4].item() == pytest.approx(0.8)
    # a ground point of the ego frame lifts back onto itself
    P = np.array([30.0, -4.0, 0.0, 1.0])
    pc = lidar2cam @ P
    uv = (cam.K @ pc[:3])[:2] / pc[2]
    got = lift_pixels(cam, configs.get_config("bevheight_r101_dair"), uv[None], np.zeros(1))
    np.testing.assert_allclose(got[0], P[:3], atol=1e-3)


def test_bad_calibration_is_named(tmp_path):
    (tmp_path / "d.txt").write_text("0 nan -0.2 7.0\n")
    with pytest.raises(calib.CalibError, match="d.txt: denorm contains NaN"):
        calib.load_rope3d(ROPE3D / "calib.txt", tmp_path / "d.txt")
    with pytest.raises(calib.CalibError, match="missing.txt: file not found"):
        calib.load_rope3d(tmp_path / "missing.txt", ROPE3D / "denorm.txt")
    (tmp_path / "c.txt").write_text("P0: 1 2 3\n")
    with pytest.raises(calib.CalibError, match="c.txt: no 'P2:' line"):
        calib.load_rope3d(tmp_path / "c.txt", ROPE3D / "denorm.txt")
    (tmp_path / "K.json").write_text(json.dumps({"cam_K": [1, 0, 0, 0, float("nan"), 0, 0, 0, 1]}))
    (tmp_path / "E.json").write_text(json.dumps({"rotation": np.eye(3).tolist(), "translation": [0, 0, 1]}))
    with pytest.raises(calib.CalibError, match="K.json: cam_K contains NaN"):
        calib.load_dair(tmp_path / "K.json", tmp_path / "E.json")
    (tmp_path / "E2.json").write_text("{")
    with pytest.raises(calib.CalibError, match="E2.json: not valid JSON"):
        calib.load_dair(tmp_path / "K.json", tmp_path / "E2.json")


def test_ida_matches_bevheight():
    ida, info = calib.ida_for_resize(1080, 1920, 864, 1536)
    np.testing.assert_allclose(ida, np.diag([0.8, 0.8, 1, 1]))
    assert info["crop"] == [0, 0, 1536, 864]
    ida, info = calib.ida_for_resize(1080, 1920, 576, 1024)
    assert info["resize_dims"] == [1024, 576] and info["crop"] == [0, 0, 1024, 576]
    ida, info = calib.ida_for_resize(1080, 1920, 64, 128)  # wider crop: keep the bottom rows
    assert info["resize_dims"] == [128, 72] and ida[1, 3] == -8


def test_height_bins_and_frustum():
    cfg = configs.get_config("bevheight_r101_dair")
    b = height_bins(cfg)
    assert b.shape == (90,) and b[0] == -2.0
    assert b[45].item() == pytest.approx(-2 + 0.5**1.5 * 2, abs=1e-6)
    f = create_frustum(cfg)
    assert f.shape == (90, 54, 96, 4)
    assert f[0, 0, -1, 0].item() == 1535.0 and f[0, -1, 0, 1].item() == 863.0


def test_inverse4x4():
    g = torch.Generator().manual_seed(0)
    m = torch.randn(5, 4, 4, generator=g, dtype=torch.float64) + 3 * torch.eye(4, dtype=torch.float64)
    torch.testing.assert_close(inverse4x4(m), torch.linalg.inv(m))


def test_voxel_pool_matches_loop_and_truncates():
    cfg = configs.get_config("micro_basic")
    lower, size, num = grid_params(cfg)
    g = torch.Generator().manual_seed(0)
    geom = torch.rand(2, 3, 4, 5, 3, generator=g) * torch.tensor([130.0, 130.0, 12.0]) - torch.tensor([10.0, 65.0, 7.0])
    geom[0, 0, 0, 0] = torch.tensor([-3.0, 0.0, 0.0])  # within one cell below x = 0: truncates into cell 0
    geom[0, 0, 0, 1] = torch.tensor([-7.0, 0.0, 0.0])  # more than a cell below: dropped
    feats = torch.randn(2, 3, 4, 5, 7, generator=g)
    got = voxel_pool(geom, feats, lower, size, num)
    nx, ny, nz = num
    want = torch.zeros(2, 7, ny, nx)
    for b in range(2):
        for p, f in zip(geom[b].reshape(-1, 3), feats[b].reshape(-1, 7)):
            i = [int((p[k] - lower[k]) / size[k]) for k in range(3)]  # int() truncates toward zero
            if 0 <= i[0] < nx and 0 <= i[1] < ny and 0 <= i[2] < nz:
                want[b, :, i[1], i[0]] += f
    torch.testing.assert_close(got, want)
    assert got[0, :, 8, 0].abs().sum() > 0


def test_reference_plane_conversion_between_layouts():
    """A road-plane camera lifted into a model measuring from a plane 2 m up: the plane
    moves 2 m towards the camera and the ego frame is rebuilt on it; a virtual-LiDAR
    camera lifted into a road model needs the plane's height and moves the ego down."""
    rope = calib.load_rope3d(ROPE3D / "calib.txt", ROPE3D / "denorm.txt")
    vl = {"plane": "virtual_lidar", "above_ground": 2.0}
    moved = calib.to_reference(rope, vl)
    assert moved.plane == "virtual_lidar"
    assert math.isclose(moved.reference_height, rope.reference_height - 2.0, abs_tol=1e-9)
    assert np.allclose(moved.sensor2ego[:3, :3], rope.sensor2ego[:3, :3])
    assert math.isclose(moved.sensor2ego[2, 3], rope.sensor2ego[2, 3] - 2.0, abs_tol=1e-9)
    # A point on the road is 2 m below the new ego z = 0.
    n = np.asarray(rope.denorm[:3]) / np.linalg.norm(rope.denorm[:3])
    on_road = -n * rope.reference_height
    ego = moved.sensor2ego @ np.append(on_road, 1.0)
    assert math.isclose(ego[2], -2.0, abs_tol=1e-9)
    assert calib.to_reference(rope, {"plane": "ground"}) is rope
    with pytest.raises(calib.CalibError, match="above_ground"):
        calib.to_reference(rope, {"plane": "virtual_lidar", "above_ground": None})
    with pytest.raises(calib.CalibError, match="below the camera"):
        calib.to_reference(rope, {"plane": "virtual_lidar", "above_ground": 50.0})

    dair = calib.synthetic_camera(height=6.0)
    with pytest.raises(calib.CalibError, match="virtual-LiDAR plane lies"):
        calib.to_reference(dair, {"plane": "ground"})
    from dataclasses import replace

    down = calib.to_reference(replace(dair, plane_above_road=2.0), {"plane": "ground"})
    assert math.isclose(down.reference_height, 8.0, abs_tol=1e-9)
    assert math.isclose(down.sensor2ego[2, 3], dair.sensor2ego[2, 3] + 2.0, abs_tol=1e-9)


def test_bevheight_experiment_configs():
    """The eight BEVHeight experiment files (ADLab-AutoDrive/BEVHeight exps/dair-v2x/, exps/rope3d/
    at commit dfc9cba): grid, height bins, reference plane and coder ranges per file."""
    for name, depth, x_max, cell, bins, plane in [
        ("bevheight_r50_dair_102", 50, 102.4, 0.8, (-2.0, 0.0, 90), "virtual_lidar"),
        ("bevheight_r50_dair_140", 50, 140.8, 0.8, (-2.0, 0.0, 90), "virtual_lidar"),
        ("bevheight_r101_dair_102", 101, 102.4, 0.4, (-2.0, 0.0, 90), "virtual_lidar"),
        ("bevheight_r101_dair_140", 101, 140.8, 0.4, (-2.0, 0.0, 90), "virtual_lidar"),
        ("bevheight_r50_rope3d_102", 50, 102.4, 0.8, (-1.5, 3.0, 180), "ground"),
        ("bevheight_r50_rope3d_140", 50, 140.8, 0.8, (-1.5, 3.0, 180), "ground"),
        ("bevheight_r101_rope3d_102", 101, 102.4, 0.4, (-1.5, 3.0, 180), "ground"),
        ("bevheight_r101_rope3d_140", 101, 140.8, 0.4, (-1.5, 3.0, 180), "ground"),
        ("heightformer_r101_rope3d", 101, 140.8, 0.4, (-1.5, 3.0, 180), "ground"),
    ]:
        cfg = configs.get_config(name)
        assert cfg["backbone"]["depth"] == depth
        assert (cfg["image"]["height"], cfg["image"]["width"]) == (864, 1536)
        assert cfg["voxel"]["x"] == [0.0, x_max, cell] and cfg["voxel"]["y"] == [-x_max / 2, x_max / 2, cell]
        hb = cfg["height_bins"]
        assert (hb["min"], hb["max"], hb["num"]) == bins
        assert cfg["height_reference"]["plane"] == plane
        assert cfg["coder"]["voxel_size"][:2] == [cell / 4, cell / 4]
        want_post = [0.0, -61.2, -10.0, 122.4, 61.2, 10.0] if x_max < 140 else [0.0, -70.4, -10.0, 140.8, 70.4, 10.0]
        assert cfg["coder"]["post_center_range"] == want_post
        X, Y, _ = configs.bev_cells(cfg)
        assert X == Y == round(x_max / cell)
    assert configs.get_config("heightformer_r101_rope3d")["dmsc"]["enabled"]


def test_frustum_pixels_are_bevheights_linspace_and_geometry_is_float64():
    cfg = configs.get_config("heightformer_r101_dair")
    W, fw = cfg["image"]["width"], cfg["image"]["width"] // cfg["downsample"]
    u = pixel_positions(W, fw)
    # BEVHeight's torch.linspace(0, W - 1, fw), to float32 rounding, with exact ends
    lin = torch.linspace(0, W - 1, fw, dtype=torch.float64)
    assert u.dtype == torch.float32 and u[0] == 0 and u[-1] == W - 1
    assert ((u.double() - lin).abs() <= (W - 1) * 2.0**-24).all()
    # float32 frustum and camera in, float64 positions out
    cam = calib.load_rope3d(ROPE3D / "calib.txt", ROPE3D / "denorm.txt").with_resize(
        cfg["image"]["height"], cfg["image"]["width"]
    )
    fr = create_frustum(cfg)
    g = get_geometry(fr, cam.mats())
    assert fr.dtype == torch.float32 and g.dtype == torch.float64
    g64 = get_geometry(fr.double(), cam.mats(dtype=torch.float64))
    mats32 = {k: v.double() for k, v in cam.mats().items()}
    assert torch.equal(g, get_geometry(fr.double(), mats32))  # upcast first, then all float64
    finite = g.isfinite() & g64.isfinite() & (g64.abs() < 200)
    assert finite.any() and ((g - g64).abs()[finite] < 1e-3).all()
