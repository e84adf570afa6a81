//! Multi-scale deformable attention sampling (Deformable-DETR's
//! `MSDeformAttn` core): `shaders/ms_deform_attn.wgsl`.

use crate::gpu::gpu_params;

use super::{grid_1d, shader, shape_err};
use crate::gpu::{GpuError, KernelKey, Recorder, Result, ShaderSource, Tensor};

pub const SHADER: ShaderSource = shader!("ms_deform_attn", Params);

pub const MAX_LEVELS: usize = 8;

gpu_params! {
pub(crate) struct Params {
    /// Per level: height, width, first row of the level in `value`.
    levels: [[u32; 4]; MAX_LEVELS],
    nq: u32,
    heads: u32,
    dim: u32,
    nlevels: u32,
    points: u32,
    rows: u32,
    total: u32,
    /// 1 where every index is below 2^24: the invocation's coordinates divide
    /// in float arithmetic (`div_small`) by the reciprocals below.
    small: u32,
    inv_dim: f32,
    inv_heads: f32,
    inv_nq: f32,
    _pad: u32,
}
}

/// Records the sampling: `value` [n, Σ h·w, heads, dim] (levels stacked in
/// order), `loc` [n, nq, heads, levels, points, 2] as normalised (x, y),
/// `attn` [n, nq, heads, levels, points] (already softmaxed), `out` [n, nq,
/// heads, dim]. `levels` are the (h, w) of each level.
pub fn ms_deform_attn(
    rec: &mut Recorder<'_>,
    value: &Tensor,
    levels: &[(usize, usize)],
    loc: &Tensor,
    attn: &Tensor,
    out: &Tensor,
) -> Result<()> {
    ms_deform_attn_with(rec, value, levels, loc, attn, out, FLOAT_DIV_MAX)
}

/// Outputs up to this many index their coordinates in float arithmetic.
const FLOAT_DIV_MAX: usize = 1 << 24;

/// `ms_deform_attn`, dividing in float arithmetic up to `float_max` outputs
/// (tests lower it to reach the integer division).
fn ms_deform_attn_with(
    rec: &mut Recorder<'_>,
    value: &Tensor,
    levels: &[(usize, usize)],
    loc: &Tensor,
    attn: &Tensor,
    out: &Tensor,
    float_max: usize,
) -> Result<()> {
    let op = "ms_deform_attn";
    if levels.is_empty() || levels.len() > MAX_LEVELS {
        return Err(GpuError::Invalid { op, detail: format!("{} levels (1..={MAX_LEVELS} supported)", levels.len()) });
    }
    let (n, rows, heads, dim) = match value.shape() {
        &[a, b, c, d] => (a, b, c, d),
        s => return Err(shape_err(op, format!("value must be [n, rows, heads, dim], got {s:?}"))),
    };
    let total_rows: usize = levels.iter().map(|(h, w)| h * w).sum();
    if total_rows != rows {
        return Err(shape_err(op, format!("levels {levels:?} hold {total_rows} positions, value has {rows}")));
    }
    let (nq, points) = match loc.shape() {
        &[a, q, m, l, pt, 2] if a == n && m == heads && l == levels.len() => (q, pt),
        s => return Err(shape_err(op, format!("locations {s:?} should be [{n}, nq, {heads}, {}, points, 2]", levels.len()))),
    };
    if attn.shape() != [n, nq, heads, levels.len(), points] || out.shape() != [n, nq, heads, dim] {
        return Err(shape_err(
            op,
            format!(
                "weights {:?} / output {:?} do not match [n={n}, nq={nq}, heads={heads}, levels, points={points}] / dim {dim}",
                attn.shape(),
                out.shape()
            ),
        ));
    }
    let mut p = Params {
        levels: [[0; 4]; MAX_LEVELS],
        nq: nq as u32,
        heads: heads as u32,
        dim: dim as u32,
        nlevels: levels.len() as u32,
        points: points as u32,
        rows: rows as u32,
        total: out.numel() as u32,
        small: (out.numel() <= float_max) as u32,
        inv_dim: 1.0 / dim as f32,
        inv_heads: 1.0 / heads as f32,
        inv_nq: 1.0 / nq as f32,
        _pad: 0,
    };
    let mut start = 0;
    for (i, &(h, w)) in levels.iter().enumerate() {
        p.levels[i] = [h as u32, w as u32, start as u32, 0];
        start += h * w;
    }
    let groups = grid_1d(rec, out.numel())?;
    rec.dispatch(&SHADER, &KernelKey::new(&SHADER, "main"), &p, &[value.into(), loc.into(), attn.into(), out.into()], groups)
}

/// CPU reference, written as `grid_sample` would do it per level: unnormalise,
/// take the four neighbours with zero padding, blend, weight and sum.
pub fn ms_deform_attn_ref(
    value: &[f32],
    shape: [usize; 4],
    levels: &[(usize, usize)],
    loc: &[f32],
    attn: &[f32],
    nq: usize,
    points: usize,
) -> Vec<f32> {
    let [n, rows, heads, dim] = shape;
    let nl = levels.len();
    let mut out = vec![0f32; n * nq * heads * dim];
    let starts: Vec<usize> = levels
        .iter()
        .scan(0, |s, &(h, w)| {
            let v = *s;
            *s += h * w;
            Some(v)
        })
        .collect();
    for b in 0..n {
        for q in 0..nq {
            for m in 0..heads {
                for d in 0..dim {
                    let mut acc = 0f64;
                    for (l, &(h, w)) in levels.iter().enumerate() {
                        let fetch = |y: i64, x: i64| -> f64 {
                            if y < 0 || x < 0 || y >= h as i64 || x >= w as i64 {
                                return 0.0;
                            }
                            let r = starts[l] + y as usize * w + x as usize;
                            value[((b * rows + r) * heads + m) * dim + d] as f64
                        };
                        for s in 0..points {
                            let a = (((b * nq + q) * heads + m) * nl + l) * points + s;
                            let px = loc[2 * a] as f64 * w as f64 - 0.5;
                            let py = loc[2 * a + 1] as f64 * h as f64 - 0.5;
                            let (x0, y0) = (px.floor(), py.floor());
                            let (fx, fy) = (px - x0, py - y0);
                            let (xi, yi) = (x0 as i64, y0 as i64);
                            let v = (1.0 - fy) * ((1.0 - fx) * fetch(yi, xi) + fx * fetch(yi, xi + 1))
                                + fy * ((1.0 - fx) * fetch(yi + 1, xi) + fx * fetch(yi + 1, xi + 1));
                            acc += attn[a] as f64 * v;
                        }
                    }
                    out[((b * nq + q) * heads + m) * dim + d] = acc as f32;
                }
            }
        }
    }
    out
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::gpu::DType;
    use crate::ops::testutil::{assert_close, gpu, rand_vec};

    #[test]
    fn random_locations_match_reference() {
        let Some(g) = gpu() else { return };
        let levels = [(7usize, 9usize), (4, 5), (2, 3)];
        let rows: usize = levels.iter().map(|(h, w)| h * w).sum();
        let (n, heads, dim, nq, points) = (2, 3, 5, 11, 4);
        let value = rand_vec(n * rows * heads * dim, 1);
        // Locations spread a little beyond [0, 1] to exercise zero padding.
        let loc: Vec<f32> = rand_vec(n * nq * heads * levels.len() * points * 2, 2).iter().map(|v| 0.5 + 0.65 * v).collect();
        let attn: Vec<f32> = rand_vec(n * nq * heads * levels.len() * points, 3).iter().map(|v| v.abs()).collect();
        let tv = g.upload(&[n, rows, heads, dim], &value).unwrap();
        let tl = g.upload(&[n, nq, heads, levels.len(), points, 2], &loc).unwrap();
        let ta = g.upload(&[n, nq, heads, levels.len(), points], &attn).unwrap();
        let want = ms_deform_attn_ref(&value, [n, rows, heads, dim], &levels, &loc, &attn, nq, points);
        // Coordinates divided in float arithmetic, then as integers.
        for float_max in [FLOAT_DIV_MAX, 0] {
            let out = g.empty(&[n, nq, heads, dim], DType::F32).unwrap();
            let mut rec = g.recorder();
            ms_deform_attn_with(&mut rec, &tv, &levels, &tl, &ta, &out, float_max).unwrap();
            rec.submit().unwrap();
            // f32 in the shader against f64 here, same order: 1e-5.
            assert_close(&format!("ms_deform_attn float_max {float_max}"), &g.read(&out).unwrap(), &want, 1e-5);
        }
    }

    /// Hand-made: one level 2×2 holding 1, 2, 3, 4; a location at the centre of
    /// pixel (1, 0) returns 2 exactly, the midpoint of all four returns 2.5,
    /// and a location half a pixel outside the left edge returns half of the
    /// edge pixel (its other neighbour is zero padding).
    #[test]
    fn known_offsets_give_known_values() {
        let Some(g) = gpu() else { return };
        let value = [1.0f32, 2.0, 3.0, 4.0];
        let locs = [0.75f32, 0.25, 0.5, 0.5, 0.0, 0.25];
        let tv = g.upload(&[1, 4, 1, 1], &value).unwrap();
        let tl = g.upload(&[1, 3, 1, 1, 1, 2], &locs).unwrap();
        let ta = g.upload(&[1, 3, 1, 1, 1], &[1.0, 1.0, 1.0]).unwrap();
        let out = g.empty(&[1, 3, 1, 1], DType::F32).unwrap();
        let mut rec = g.recorder();
        ms_deform_attn(&mut rec, &tv, &[(2, 2)], &tl, &ta, &out).unwrap();
        rec.submit().unwrap();
        assert_eq!(g.read(&out).unwrap(), vec![2.0, 2.5, 0.5]);
    }
}
