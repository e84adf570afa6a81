"""The height lift: frustum points (u, v, h) to ego-frame positions.

For a feature pixel (u, v) in network-image coordinates and a height bin h:

    (u', v', h', 1) = ida^-1 (u, v, h, 1)            undo the resize/crop
    p   = S2V K^-1 (10u', 10v', 10, 1)                a point on the pixel's ray, virtual frame
    P_v = ((h_ref - h') / p_y) p                      the ray meets "height h' above the plane"
    P_e = bda S2E S2V^-1 (P_v, 1)

The virtual frame has +y pointing down along the ground normal, origin at
the camera, so y = h_ref is the reference plane. This is BEVHeight's
`height2localtion`, operation for operation (the factor 10 included).

Feature pixels sit at u = linspace(0, W-1, w), v = linspace(0, H-1, h) of
the network image (BEVHeight's frustum), not at the cell centres.

The arithmetic is float64 whatever the inputs' dtype (the frustum and the
camera matrices stay as given, float32 in the network). The positions only
feed voxel pooling, whose cell index truncates: in float32 a position 100 m
out carries ~1e-5 m of rounding, which moves the points lying that close to a
cell border into the next cell, differently in every implementation (each
such point moves a whole feature vector: 3e-4 relative at 0.4 m cells). In
float64 two implementations agree point for point. BEVHeight computes this in
float32; the two differ only at those border points.
"""

from __future__ import annotations

import torch


def height_bins(cfg: dict, dtype: torch.dtype = torch.float32) -> torch.Tensor:
    """BEVHeight's "DID" spacing: h_i = min + (i/N)^alpha (max - min), i = 0..N-1 (float64 then `dtype`)."""
    b = cfg["height_bins"]
    i = torch.arange(b["num"], dtype=torch.float64) / b["num"]
    return (b["min"] + i ** b["alpha"] * (b["max"] - b["min"])).to(dtype)


def pixel_positions(size: int, n: int, dtype: torch.dtype = torch.float32) -> torch.Tensor:
    """BEVHeight's linspace(0, size - 1, n), as i * ((size - 1) / (n - 1)) in float64 then `dtype`:
    one division and one product per value, so every implementation rounds it alike
    (torch.linspace's own rounding differs between its scalar and vector paths)."""
    step = (size - 1) / (n - 1) if n > 1 else 0.0
    return (torch.arange(n, dtype=torch.float64) * step).to(dtype)


def create_frustum(cfg: dict, dtype: torch.dtype = torch.float32) -> torch.Tensor:
    """(D, h, w, 4): (u, v, height, 1) per frustum point, in `dtype` (the engine's is float32)."""
    H, W = cfg["image"]["height"], cfg["image"]["width"]
    fh, fw = H // cfg["downsample"], W // cfg["downsample"]
    d = height_bins(cfg, dtype).view(-1, 1, 1).expand(-1, fh, fw)
    D = d.shape[0]
    u = pixel_positions(W, fw, dtype).view(1, 1, fw).expand(D, fh, fw)
    v = pixel_positions(H, fh, dtype).view(1, fh, 1).expand(D, fh, fw)
    return torch.stack((u, v, d, torch.ones_like(d)), -1)


def inverse4x4(m: torch.Tensor) -> torch.Tensor:
    """Batched 4x4 inverse by cofactors: plain arithmetic, so it exports to ONNX."""
    a = [[m[..., i, j] for j in range(4)] for i in range(4)]
    s0 = a[0][0] * a[1][1] - a[1][0] * a[0][1]
    s1 = a[0][0] * a[1][2] - a[1][0] * a[0][2]
    s2 = a[0][0] * a[1][3] - a[1][0] * a[0][3]
    s3 = a[0][1] * a[1][2] - a[1][1] * a[0][2]
    s4 = a[0][1] * a[1][3] - a[1][1] * a[0][3]
    s5 = a[0][2] * a[1][3] - a[1][2] * a[0][3]
    c5 = a[2][2] * a[3][3] - a[3][2] * a[2][3]
    c4 = a[2][1] * a[3][3] - a[3][1] * a[2][3]
    c3 = a[2][1] * a[3][2] - a[3][1] * a[2][2]
    c2 = a[2][0] * a[3][3] - a[3][0] * a[2][3]
    c1 = a[2][0] * a[3][2] - a[3][0] * a[2][2]
    c0 = a[2][0] * a[3][1] - a[3][0] * a[2][1]
    det = s0 * c5 - s1 * c4 + s2 * c3 + s3 * c2 - s4 * c1 + s5 * c0
    inv = 1.0 / det
    r = [
        [
            (a[1][1] * c5 - a[1][2] * c4 + a[1][3] * c3),
            (-a[0][1] * c5 + a[0][2] * c4 - a[0][3] * c3),
            (a[3][1] * s5 - a[3][2] * s4 + a[3][3] * s3),
            (-a[2][1] * s5 + a[2][2] * s4 - a[2][3] * s3),
        ],
        [
            (-a[1][0] * c5 + a[1][2] * c2 - a[1][3] * c1),
            (a[0][0] * c5 - a[0][2] * c2 + a[0][3] * c1),
            (-a[3][0] * s5 + a[3][2] * s2 - a[3][3] * s1),
            (a[2][0] * s5 - a[2][2] * s2 + a[2][3] * s1),
        ],
        [
            (a[1][0] * c4 - a[1][1] * c2 + a[1][3] * c0),
            (-a[0][0] * c4 + a[0][1] * c2 - a[0][3] * c0),
            (a[3][0] * s4 - a[3][1] * s2 + a[3][3] * s0),
            (-a[2][0] * s4 + a[2][1] * s2 - a[2][3] * s0),
        ],
        [
            (-a[1][0] * c3 + a[1][1] * c1 - a[1][2] * c0),
            (a[0][0] * c3 - a[0][1] * c1 + a[0][2] * c0),
            (-a[3][0] * s3 + a[3][1] * s1 - a[3][2] * s0),
            (a[2][0] * s3 - a[2][1] * s1 + a[2][2] * s0),
        ],
    ]
    return torch.stack([torch.stack(row, -1) for row in r], -2) * inv[..., None, None]


def get_geometry(frustum: torch.Tensor, mats: dict) -> torch.Tensor:
    """frustum (D, h, w, 4); mats of one camera per batch item:
    intrin (B,4,4), ida (B,4,4), sensor2ego (B,4,4), sensor2virtual (B,4,4),
    reference_height (B,), bda (B,4,4). Returns (B, D, h, w, 3) ego positions, float64.
    """
    f64 = torch.float64
    mats = {k: mats[k].to(f64) for k in ("intrin", "ida", "sensor2ego", "sensor2virtual", "reference_height", "bda")}
    B = mats["intrin"].shape[0]
    p = frustum.to(f64).unsqueeze(0).unsqueeze(-1)  # (1, D, h, w, 4, 1)
    p = inverse4x4(mats["ida"]).view(B, 1, 1, 1, 4, 4) @ p
    height = mats["reference_height"].view(B, 1, 1, 1) - p[..., 2, 0]
    ray = torch.cat((p[..., :2, :] * 10.0, torch.full_like(p[..., 2:3, :], 10.0), p[..., 3:, :]), dim=-2)
    to_virtual = mats["sensor2virtual"] @ inverse4x4(mats["intrin"])
    pv = to_virtual.view(B, 1, 1, 1, 4, 4) @ ray
    ratio = height / pv[..., 1, 0]
    pv = torch.cat((pv[..., :3, :] * ratio[..., None, None], torch.ones_like(pv[..., 3:, :])), dim=-2)
    to_ego = mats["bda"] @ mats["sensor2ego"] @ inverse4x4(mats["sensor2virtual"])
    return (to_ego.view(B, 1, 1, 1, 4, 4) @ pv)[..., :3, 0]
