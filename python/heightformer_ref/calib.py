"""Calibration: DAIR-V2X-I (JSON pair) and Rope3D (P2 + denorm), the virtual frame,
the image-augmentation matrix for resizing, and the 27-value camera vector.

Frames
- camera: x right, y down, z forward.
- virtual: the camera frame rotated so that +y is the ground normal pointing
  down; same origin. The reference plane is y = h_ref.
- ego: DAIR's virtual-LiDAR frame (x forward, y left, z up; z = 0 is the
  reference plane); for Rope3D a ground frame built from the denorm the same
  way BEVHeight's converter does (origin on the ground below the camera).

Reference planes: a model measures heights from the plane of its training data
(config "height_reference"): "virtual_lidar" (DAIR-V2X-I's virtual-LiDAR z = 0
plane) or "ground" (the road, Rope3D's denorm). `to_reference` moves a camera's
plane to the model's and rebuilds the ego frame on it.
"""

from __future__ import annotations

import json
import math
from dataclasses import dataclass, field, replace
from pathlib import Path

import numpy as np
import torch


class CalibError(ValueError):
    pass


def _finite(arr, what: str, path) -> np.ndarray:
    arr = np.asarray(arr, dtype=np.float64)
    if not np.all(np.isfinite(arr)):
        raise CalibError(f"{path}: {what} contains NaN or infinite values: {arr.ravel().tolist()}")
    return arr


@dataclass
class Camera:
    K: np.ndarray  # 3x3 intrinsics of the source image
    sensor2ego: np.ndarray  # 4x4 camera -> ego
    denorm: np.ndarray  # ground plane a b c d in camera coordinates, (a,b,c) pointing up
    source_size: tuple[int, int]  # (H, W) of the source image
    ida: np.ndarray = field(default_factory=lambda: np.eye(4))
    bda: np.ndarray = field(default_factory=lambda: np.eye(4))
    origin: str = ""
    plane: str = "ground"  # what `denorm` is: "ground" (road) or "virtual_lidar"
    plane_above_road: float | None = None  # height of a virtual-LiDAR plane over the road, if known

    def __post_init__(self):
        for name in ("K", "sensor2ego", "denorm", "ida", "bda"):
            _finite(getattr(self, name), name, self.origin or "camera")
        n = np.linalg.norm(self.denorm[:3])
        if n < 1e-9:
            raise CalibError(f"{self.origin or 'camera'}: ground-plane normal is zero")
        if abs(np.linalg.det(self.K)) < 1e-9:
            raise CalibError(f"{self.origin or 'camera'}: intrinsic matrix is singular")

    @property
    def sensor2virtual(self) -> np.ndarray:
        return sensor2virtual(self.denorm)

    @property
    def reference_height(self) -> float:
        return reference_height(self.denorm)

    def with_resize(self, net_h: int, net_w: int) -> "Camera":
        H, W = self.source_size
        ida, _ = ida_for_resize(H, W, net_h, net_w)
        return replace(self, ida=ida)

    def mats(self, batch: int = 1, dtype: torch.dtype = torch.float32) -> dict:
        """The tensors the network takes (float32, or `dtype`; batch of identical cameras)."""
        intrin = np.eye(4)
        intrin[:3, :3] = self.K
        m = {
            "intrin": intrin,
            "ida": self.ida,
            "sensor2ego": self.sensor2ego,
            "sensor2virtual": self.sensor2virtual,
            "bda": self.bda,
        }
        out = {k: torch.tensor(v, dtype=dtype).expand(batch, 4, 4).contiguous() for k, v in m.items()}
        out["reference_height"] = torch.full((batch,), self.reference_height, dtype=dtype)
        out["camera_vector"] = camera_vector(out)
        return out

    def to_json(self) -> dict:
        return {
            "K": self.K.tolist(),
            "sensor2ego": self.sensor2ego.tolist(),
            "denorm": self.denorm.tolist(),
            "source_size": list(self.source_size),
            "ida": self.ida.tolist(),
            "bda": self.bda.tolist(),
            "sensor2virtual": self.sensor2virtual.tolist(),
            "reference_height": self.reference_height,
            "origin": self.origin,
            "plane": self.plane,
        }


def rodrigues(rvec: np.ndarray) -> np.ndarray:
    theta = float(np.linalg.norm(rvec))
    if theta < 1e-12:
        return np.eye(3)
    k = rvec / theta
    Kx = np.array([[0, -k[2], k[1]], [k[2], 0, -k[0]], [-k[1], k[0], 0]])
    return np.eye(3) + math.sin(theta) * Kx + (1 - math.cos(theta)) * (Kx @ Kx)


def sensor2virtual(denorm: np.ndarray) -> np.ndarray:
    """Rotation taking the down normal -n/|n| onto +y (axis -n x y, angle acos), no translation."""
    target = -np.asarray(denorm[:3], dtype=np.float64)
    target = target / np.linalg.norm(target)
    y = np.array([0.0, 1.0, 0.0])
    theta = math.acos(max(-1.0, min(1.0, float(target @ y))))
    axis = np.cross(target, y)
    n = np.linalg.norm(axis)
    R = np.eye(3) if n < 1e-12 else rodrigues(axis / n * theta)
    m = np.eye(4)
    m[:3, :3] = R
    return m


def reference_height(denorm: np.ndarray) -> float:
    return float(abs(denorm[3]) / np.linalg.norm(denorm[:3]))


def plane_from_lidar(lidar2cam: np.ndarray) -> np.ndarray:
    """Denorm of the ego z = 0 plane: normal = ego +z in camera coordinates, d = -n.t."""
    n = lidar2cam[:3, 2]
    t = lidar2cam[:3, 3]
    return np.array([n[0], n[1], n[2], -float(n @ t)])


def ida_for_resize(H: int, W: int, fh: int, fw: int):
    """BEVHeight's test-time ida: scale r = max(fh/H, fw/W) to (floor(W r), floor(H r)),
    then crop fw x fh with the horizontal crop centred and the vertical crop at the bottom.
    Returns (ida 4x4, dict with resize, resize_dims (W, H) and crop (x0, y0, x1, y1)).
    """
    r = max(fh / H, fw / W)
    # 1e-6 guards int() against products like 1023.9999999999999
    new_w, new_h = int(W * r + 1e-6), int(H * r + 1e-6)
    crop_h = new_h - fh
    crop_w = int(max(0, new_w - fw) / 2)
    ida = np.eye(4)
    ida[0, 0] = ida[1, 1] = r
    ida[0, 3] = -crop_w
    ida[1, 3] = -crop_h
    return ida, {"resize": r, "resize_dims": [new_w, new_h], "crop": [crop_w, crop_h, crop_w + fw, crop_h + fh]}


def camera_vector(mats: dict) -> torch.Tensor:
    """BEVHeight's 27 camera inputs: fx, fy, cx, cy, ida[0,0], ida[0,1], ida[0,3], ida[1,0],
    ida[1,1], ida[1,3], bda[0,0], bda[0,1], bda[1,0], bda[1,1], bda[2,2], sensor2ego[:3, :4] row-major."""
    K, ida, bda, s2e = mats["intrin"], mats["ida"], mats["bda"], mats["sensor2ego"]
    parts = [
        K[:, 0, 0],
        K[:, 1, 1],
        K[:, 0, 2],
        K[:, 1, 2],
        ida[:, 0, 0],
        ida[:, 0, 1],
        ida[:, 0, 3],
        ida[:, 1, 0],
        ida[:, 1, 1],
        ida[:, 1, 3],
        bda[:, 0, 0],
        bda[:, 0, 1],
        bda[:, 1, 0],
        bda[:, 1, 1],
        bda[:, 2, 2],
    ]
    return torch.cat([torch.stack(parts, -1), s2e[:, :3, :4].reshape(-1, 12)], -1)


def _read_json(path: Path):
    if not path.is_file():
        raise CalibError(f"{path}: file not found")
    try:
        return json.loads(path.read_text())
    except json.JSONDecodeError as e:
        raise CalibError(f"{path}: not valid JSON ({e})") from None


def load_dair(intrinsic_json, virtuallidar_to_camera_json, source_size=(1080, 1920)) -> Camera:
    ip, ep = Path(intrinsic_json), Path(virtuallidar_to_camera_json)
    ij, ej = _read_json(ip), _read_json(ep)
    try:
        K = _finite([float(v) for v in ij["cam_K"]], "cam_K", ip).reshape(3, 3)
    except (KeyError, TypeError, ValueError) as e:
        raise CalibError(f"{ip}: needs 'cam_K' with 9 numbers ({e})") from None
    try:
        R = _finite([[float(v) for v in row] for row in ej["rotation"]], "rotation", ep).reshape(3, 3)
        t = _finite([float(np.ravel(v)[0]) for v in ej["translation"]], "translation", ep).reshape(3)
    except (KeyError, TypeError, ValueError) as e:
        raise CalibError(f"{ep}: needs 'rotation' (3x3) and 'translation' (3) ({e})") from None
    lidar2cam = np.eye(4)
    lidar2cam[:3, :3], lidar2cam[:3, 3] = R, t
    return Camera(
        K,
        np.linalg.inv(lidar2cam),
        plane_from_lidar(lidar2cam),
        tuple(source_size),
        origin=f"{ip} + {ep}",
        plane="virtual_lidar",
    )


def rope3d_ground_frame(denorm: np.ndarray) -> np.ndarray:
    """camera -> ground frame (x forward, y left, z up, origin on the ground under the camera),
    BEVHeight's gen_info_rope3d construction."""
    Rx = np.array([[1.0, 0, 0], [0, 0, 1], [0, -1, 0]])
    Rz = np.array([[0.0, 1, 0], [-1, 0, 0], [0, 0, 1]])
    m = np.eye(4)
    m[:3, :3] = Rz @ Rx @ sensor2virtual(denorm)[:3, :3]
    m[:3, 3] = [0.0, 0.0, reference_height(denorm)]
    return m


def load_rope3d(calib_txt, denorm_txt, source_size=(1080, 1920)) -> Camera:
    cp, dp = Path(calib_txt), Path(denorm_txt)
    for p in (cp, dp):
        if not p.is_file():
            raise CalibError(f"{p}: file not found")
    P2 = None
    for line in cp.read_text().splitlines():
        f = line.split()
        if f and f[0] == "P2:":
            try:
                P2 = np.array([float(v) for v in f[1:13]]).reshape(3, 4)
            except ValueError as e:
                raise CalibError(f"{cp}: bad P2 line ({e})") from None
    if P2 is None:
        raise CalibError(f"{cp}: no 'P2:' line with 12 numbers")
    K = _finite(P2[:, :3], "P2", cp)
    try:
        denorm = np.array([float(v) for v in dp.read_text().split()[:4]])
        if denorm.size != 4:
            raise ValueError("needs 4 numbers")
    except ValueError as e:
        raise CalibError(f"{dp}: expected 'a b c d' ({e})") from None
    denorm = _finite(denorm, "denorm", dp)
    if np.linalg.norm(denorm[:3]) < 1e-9:
        raise CalibError(f"{dp}: ground-plane normal is zero")
    return Camera(K, rope3d_ground_frame(denorm), denorm, tuple(source_size), origin=f"{cp} + {dp}")


def synthetic_camera(
    pitch_deg: float = 12.0, height: float = 6.0, f: float = 2000.0, source_size=(1080, 1920)
) -> Camera:
    """A roadside camera `height` metres above the ego z = 0 plane, pitched down, ego x forward."""
    t = math.radians(pitch_deg)
    cam2ego = np.eye(4)
    cam2ego[:3, 0] = [0.0, -1.0, 0.0]
    cam2ego[:3, 1] = [-math.sin(t), 0.0, -math.cos(t)]
    cam2ego[:3, 2] = [math.cos(t), 0.0, -math.sin(t)]
    cam2ego[:3, 3] = [0.0, 0.0, height]
    H, W = source_size
    K = np.array([[f, 0, W / 2], [0, f, H / 2], [0, 0, 1.0]])
    return Camera(
        K,
        cam2ego,
        plane_from_lidar(np.linalg.inv(cam2ego)),
        tuple(source_size),
        origin="synthetic",
        plane="virtual_lidar",
    )


def shifted_plane(denorm: np.ndarray, up: float, origin: str = "camera") -> np.ndarray:
    """The plane moved `up` metres along its normal towards the camera (normal oriented up)."""
    dn = np.asarray(denorm, dtype=np.float64)
    if dn[3] < 0:
        dn = -dn
    n = float(np.linalg.norm(dn[:3]))
    d = dn[3] - up * n
    if d <= 0.05 * n:
        raise CalibError(
            f"{origin}: the camera is {dn[3] / n:.2f} m above its reference plane, so the "
            f"model's plane {up} m above it would not lie below the camera"
        )
    return np.array([dn[0], dn[1], dn[2], d])


def to_reference(cam: Camera, ref: dict) -> Camera:
    """The camera re-expressed for a model whose heights are measured from `ref`
    (config "height_reference"): its plane moved to the model's, and the model's ego
    frame (z = 0 on that plane). DAIR cameras keep their virtual-LiDAR axes; road-plane
    cameras get the ground frame of the moved plane."""
    plane, above = ref["plane"], ref.get("above_ground")
    if cam.plane == plane:
        return cam
    if plane == "virtual_lidar":
        if above is None:
            raise CalibError(
                f"{cam.origin}: the model measures heights from the DAIR-V2X-I virtual-LiDAR "
                "plane, and this calibration gives only the road; the config does not say how "
                "far above the road that plane lies (height_reference.above_ground)"
            )
        dn = shifted_plane(cam.denorm, above, cam.origin)
        return replace(
            cam, denorm=dn, sensor2ego=rope3d_ground_frame(dn), plane="virtual_lidar", plane_above_road=above
        )
    up = cam.plane_above_road
    if up is None:
        raise CalibError(
            f"{cam.origin}: the model measures heights from the road, and a DAIR-V2X-I "
            "calibration does not say how far above the road its virtual-LiDAR plane lies"
        )
    s2e = np.array(cam.sensor2ego, dtype=np.float64)
    s2e[2, 3] += up  # ego moved down onto the road: z_model = z_lidar + up
    return replace(
        cam, denorm=shifted_plane(cam.denorm, -up, cam.origin), sensor2ego=s2e, plane="ground", plane_above_road=None
    )
