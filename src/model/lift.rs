//! The height lift: every frustum point (u, v, height bin) to its ego-frame
//! position, on the host, once per camera.
//!
//! ```text
//! (u', v', h', 1) = ida⁻¹ (u, v, h, 1)             undo the resize and crop
//! p   = S2V K⁻¹ (10u', 10v', 10, 1)                a point on the pixel's ray, virtual frame
//! P_v = ((h_ref − h') / p_y) p                     where the ray is h' above the reference plane
//! P_e = bda S2E S2V⁻¹ (P_v, 1)
//! ```
//! The arithmetic is f64 from the f32 frustum and camera matrices, in the
//! reference's operation order (cofactor inverses, products summed in index
//! order), as the reference computes it. Voxel indices truncate, and f32
//! positions 100 m out carry ~1e-5 m of rounding, which would move the points
//! that close to a cell border differently here and in the reference; in f64
//! the two agree point for point.

use super::camera::{CameraInputs, Mat4};

type Mat4d = [[f64; 4]; 4];

fn widen(m: &Mat4) -> Mat4d {
    m.map(|row| row.map(f64::from))
}
use super::config::ModelConfig;

/// Height bins: h_i = min + (i/N)^α (max − min), in f64 then f32.
pub fn height_bins(cfg: &ModelConfig) -> Vec<f32> {
    let b = &cfg.height_bins;
    (0..b.num).map(|i| (b.min + (i as f64 / b.num as f64).powf(b.alpha) * (b.max - b.min)) as f32).collect()
}

/// BEVHeight's `linspace(0, size − 1, n)` as the reference computes it:
/// i · ((size − 1)/(n − 1)) in f64, then f32.
pub fn pixel_positions(size: usize, n: usize) -> Vec<f32> {
    let step = if n > 1 { (size - 1) as f64 / (n - 1) as f64 } else { 0.0 };
    (0..n).map(|i| (i as f64 * step) as f32).collect()
}

fn matmul(a: &Mat4d, b: &Mat4d) -> Mat4d {
    let mut r = [[0f64; 4]; 4];
    for i in 0..4 {
        for j in 0..4 {
            let mut acc = 0f64;
            for k in 0..4 {
                acc += a[i][k] * b[k][j];
            }
            r[i][j] = acc;
        }
    }
    r
}

fn apply(a: &Mat4d, v: [f64; 4]) -> [f64; 4] {
    let mut r = [0f64; 4];
    for i in 0..4 {
        let mut acc = 0f64;
        for k in 0..4 {
            acc += a[i][k] * v[k];
        }
        r[i] = acc;
    }
    r
}

/// 4×4 inverse by cofactors, in the reference's expression order.
pub fn inverse4x4(m: &Mat4d) -> Mat4d {
    let a = m;
    let s0 = a[0][0] * a[1][1] - a[1][0] * a[0][1];
    let s1 = a[0][0] * a[1][2] - a[1][0] * a[0][2];
    let s2 = a[0][0] * a[1][3] - a[1][0] * a[0][3];
    let s3 = a[0][1] * a[1][2] - a[1][1] * a[0][2];
    let s4 = a[0][1] * a[1][3] - a[1][1] * a[0][3];
    let s5 = a[0][2] * a[1][3] - a[1][2] * a[0][3];
    let c5 = a[2][2] * a[3][3] - a[3][2] * a[2][3];
    let c4 = a[2][1] * a[3][3] - a[3][1] * a[2][3];
    let c3 = a[2][1] * a[3][2] - a[3][1] * a[2][2];
    let c2 = a[2][0] * a[3][3] - a[3][0] * a[2][3];
    let c1 = a[2][0] * a[3][2] - a[3][0] * a[2][2];
    let c0 = a[2][0] * a[3][1] - a[3][0] * a[2][1];
    let det = s0 * c5 - s1 * c4 + s2 * c3 + s3 * c2 - s4 * c1 + s5 * c0;
    let inv = 1.0 / det;
    let r = [
        [
            a[1][1] * c5 - a[1][2] * c4 + a[1][3] * c3,
            -a[0][1] * c5 + a[0][2] * c4 - a[0][3] * c3,
            a[3][1] * s5 - a[3][2] * s4 + a[3][3] * s3,
            -a[2][1] * s5 + a[2][2] * s4 - a[2][3] * s3,
        ],
        [
            -a[1][0] * c5 + a[1][2] * c2 - a[1][3] * c1,
            a[0][0] * c5 - a[0][2] * c2 + a[0][3] * c1,
            -a[3][0] * s5 + a[3][2] * s2 - a[3][3] * s1,
            a[2][0] * s5 - a[2][2] * s2 + a[2][3] * s1,
        ],
        [
            a[1][0] * c4 - a[1][1] * c2 + a[1][3] * c0,
            -a[0][0] * c4 + a[0][1] * c2 - a[0][3] * c0,
            a[3][0] * s4 - a[3][1] * s2 + a[3][3] * s0,
            -a[2][0] * s4 + a[2][1] * s2 - a[2][3] * s0,
        ],
        [
            -a[1][0] * c3 + a[1][1] * c1 - a[1][2] * c0,
            a[0][0] * c3 - a[0][1] * c1 + a[0][2] * c0,
            -a[3][0] * s3 + a[3][1] * s1 - a[3][2] * s0,
            a[2][0] * s3 - a[2][1] * s1 + a[2][2] * s0,
        ],
    ];
    r.map(|row| row.map(|v| v * inv))
}

/// Ego positions of the frustum, [D, h, w, 3] row-major, f64.
pub fn geometry(cfg: &ModelConfig, cam: &CameraInputs) -> Vec<f64> {
    let (fh, fw) = cfg.feature_hw();
    let us = pixel_positions(cfg.image.width, fw);
    let vs = pixel_positions(cfg.image.height, fh);
    let bins = height_bins(cfg);
    let (intrin, ida, s2e, s2v, bda) =
        (widen(&cam.intrin), widen(&cam.ida), widen(&cam.sensor2ego), widen(&cam.sensor2virtual), widen(&cam.bda));
    let ida_inv = inverse4x4(&ida);
    let to_virtual = matmul(&s2v, &inverse4x4(&intrin));
    let to_ego = matmul(&matmul(&bda, &s2e), &inverse4x4(&s2v));
    let reference_height = f64::from(cam.reference_height);
    let mut out = Vec::with_capacity(bins.len() * fh * fw * 3);
    for &d in &bins {
        for &v in &vs {
            for &u in &us {
                let p = apply(&ida_inv, [u.into(), v.into(), d.into(), 1.0]);
                let height = reference_height - p[2];
                let pv = apply(&to_virtual, [p[0] * 10.0, p[1] * 10.0, 10.0, p[3]]);
                let ratio = height / pv[1];
                let e = apply(&to_ego, [pv[0] * ratio, pv[1] * ratio, pv[2] * ratio, 1.0]);
                out.extend_from_slice(&e[..3]);
            }
        }
    }
    out
}

/// BEV cell (y·X + x) of every frustum point, or −1 where it leaves the grid.
/// Index = truncation toward zero of (P − lower) / size, with lower computed
/// in f32 as (b₀ + size/2) − size/2, so a point up to a cell below a lower
/// bound still lands in cell 0, as in the reference. The division is f64, on
/// the f32 bounds.
pub fn cells(cfg: &ModelConfig, geom: &[f64]) -> Vec<i32> {
    let axes = [&cfg.voxel.x, &cfg.voxel.y, &cfg.voxel.z];
    let size32: Vec<f32> = axes.iter().map(|r| r[2] as f32).collect();
    let lower: Vec<f64> = axes.iter().zip(&size32).map(|(r, &s)| f64::from((r[0] + r[2] / 2.0) as f32 - s / 2.0)).collect();
    let size: Vec<f64> = size32.iter().map(|&s| f64::from(s)).collect();
    let n = cfg.cells();
    geom.chunks_exact(3)
        .map(|p| {
            let idx: Vec<i64> = (0..3).map(|a| ((p[a] - lower[a]) / size[a]) as i64).collect();
            let inside = (0..3).all(|a| idx[a] >= 0 && (idx[a] as usize) < n[a]) && p.iter().all(|v| v.is_finite());
            if inside {
                (idx[1] as usize * n[0] + idx[0] as usize) as i32
            } else {
                -1
            }
        })
        .collect()
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::model::Weights;
    use std::path::Path;

    fn micro_config() -> ModelConfig {
        let dir = Path::new(env!("CARGO_MANIFEST_DIR")).join("python/tests/golden/weights/micro_basic");
        Weights::read_config(&dir).unwrap().1
    }

    #[test]
    fn pixel_positions_are_linspace_to_f32_rounding_with_exact_ends() {
        let p = pixel_positions(1536, 96);
        assert_eq!((p.len(), p[0], p[95]), (96, 0.0, 1535.0));
        for (i, &v) in p.iter().enumerate() {
            // BEVHeight's linspace values, to f32 rounding: i · 1535/95
            assert!((v as f64 - i as f64 * 1535.0 / 95.0).abs() <= 1535.0 * f32::EPSILON as f64, "{i}");
        }
        assert_eq!(pixel_positions(10, 1), vec![0.0]);
    }

    #[test]
    fn cells_divide_in_f64_so_points_near_a_border_keep_their_side() {
        let mut cfg = micro_config();
        cfg.voxel.x = [0.0, 102.4, 0.4];
        cfg.voxel.y = [-51.2, 51.2, 0.4];
        cfg.voxel.z = [-5.0, 3.0, 8.0];
        let [nx, _, _] = cfg.cells();
        // The border of x cells 250 | 251 lies at 251 · f32(0.4). 1e-6 m below
        // it, the nearest f32 is above it (f32 spacing there is 7.6e-6 m).
        let border = 251.0 * f64::from(0.4f32);
        let x = border - 1e-6;
        assert_eq!(((x as f32) / 0.4f32) as i64, 251);
        let y = 0.2; // cell 128 (lower bound −51.2)
        let geom = [x, y, 0.0, border + 1e-6, y, 0.0, -0.1, y, 0.0, 102.5, y, 0.0, x, y, f64::NAN];
        let c = cells(&cfg, &geom);
        // −0.1 truncates toward zero into cell 0, as in the reference; 102.5 is out.
        assert_eq!(c, vec![(128 * nx + 250) as i32, (128 * nx + 251) as i32, (128 * nx) as i32, -1, -1]);
    }

    #[test]
    fn geometry_lifts_a_pixel_to_its_height_above_the_plane() {
        // Identity transforms, camera 5 m above the plane: a pixel's ray meets
        // "h above the plane" where y_virtual = 5 − h; x, z follow the ray.
        let mut cfg = micro_config();
        cfg.height_bins.num = 2;
        cfg.height_bins.alpha = 1.0;
        cfg.height_bins.min = 0.0;
        cfg.height_bins.max = 2.0;
        let (fh, fw) = cfg.feature_hw();
        let eye = [[1.0, 0.0, 0.0, 0.0], [0.0, 1.0, 0.0, 0.0], [0.0, 0.0, 1.0, 0.0], [0.0, 0.0, 0.0, 1.0]];
        let (f, cx, cy) = (100.0f32, 10.0f32, 2.0f32);
        let k = [[f, 0.0, cx, 0.0], [0.0, f, cy, 0.0], [0.0, 0.0, 1.0, 0.0], [0.0, 0.0, 0.0, 1.0]];
        let cam = CameraInputs { intrin: k, ida: eye, sensor2ego: eye, sensor2virtual: eye, bda: eye, reference_height: 5.0 };
        let g = geometry(&cfg, &cam);
        let us = pixel_positions(cfg.image.width, fw);
        let vs = pixel_positions(cfg.image.height, fh);
        for (b, h) in [(0usize, 0.0f64), (1, 1.0)] {
            for (r, &v) in vs.iter().enumerate().filter(|&(_, &v)| v > cy) {
                let c = fw - 1;
                let p = &g[((b * fh + r) * fw + c) * 3..][..3];
                let depth = (5.0 - h) * f as f64 / (v - cy) as f64;
                let want = [(us[c] - cx) as f64 * depth / f as f64, 5.0 - h, depth];
                for a in 0..3 {
                    assert!((p[a] - want[a]).abs() <= 1e-9 * want[a].abs().max(1.0), "bin {b} row {r}: {p:?} vs {want:?}");
                }
            }
        }
    }
}
