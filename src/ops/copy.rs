//! Strided copies: `shaders/copy.wgsl`. Permute, slice, concat (each input
//! written at its offset in the larger output) and any other rearrangement
//! that is a strided view of up to six dimensions.

use crate::gpu::gpu_params;

use super::{grid_1d, shader, shape_err};
use crate::gpu::{GpuError, KernelKey, Recorder, Result, ShaderSource, Tensor};

pub const SHADER: ShaderSource = shader!("copy", Params);

const DIMS: usize = 6;

gpu_params! {
pub(crate) struct Params {
    /// Six sizes and strides each, innermost last, as two vec4s (16-byte
    /// elements, as uniform arrays need).
    shape: [[u32; 4]; 2],
    x_stride: [[u32; 4]; 2],
    o_stride: [[u32; 4]; 2],
    total: u32,
    x_off: u32,
    o_off: u32,
    /// Dimensions in use (the innermost `ndims` of the six).
    ndims: u32,
    /// 1 / size per dimension, for the float division of copies below 2^24
    /// elements.
    inv: [[f32; 4]; 2],
}
}

/// The same copy over fewer dimensions, as (size, source stride, destination
/// stride), innermost last: size-1 dimensions dropped, and a dimension merged
/// into the next inner one where both views step through them as one, so a
/// copy that is one contiguous run is seen to be one.
fn folded(shape: &[usize], xs: &[usize], os: &[usize]) -> Vec<(usize, usize, usize)> {
    let mut out: Vec<(usize, usize, usize)> = Vec::new();
    for d in (0..shape.len()).rev() {
        if shape[d] == 1 {
            continue;
        }
        match out.last_mut() {
            Some(inner) if xs[d] == inner.1 * inner.0 && os[d] == inner.2 * inner.0 => inner.0 *= shape[d],
            _ => out.push((shape[d], xs[d], os[d])),
        }
    }
    if out.is_empty() {
        out.push((1, 0, 0));
    }
    out.reverse();
    out
}

/// A strided view into a tensor: element offset and one stride per dimension.
#[derive(Clone, Debug)]
pub struct Strided {
    pub offset: usize,
    pub strides: Vec<usize>,
}

impl Strided {
    /// Row-major strides of `shape`.
    pub fn contiguous(shape: &[usize]) -> Strided {
        let mut strides = vec![1; shape.len()];
        for d in (0..shape.len().saturating_sub(1)).rev() {
            strides[d] = strides[d + 1] * shape[d + 1];
        }
        Strided { offset: 0, strides }
    }
    fn last_index(&self, shape: &[usize]) -> usize {
        self.offset + shape.iter().zip(&self.strides).map(|(&n, &s)| (n - 1) * s).sum::<usize>()
    }
}

/// Records `dst[view] = src[view]` over `shape` (at most six dimensions).
pub fn copy_strided(rec: &mut Recorder<'_>, src: &Tensor, sv: &Strided, dst: &Tensor, dv: &Strided, shape: &[usize]) -> Result<()> {
    copy_with(rec, src, sv, dst, dv, shape, FLOAT_DIV_MAX)
}

/// `copy_strided`, dispatches dividing in float arithmetic up to `float_max`
/// elements (tests lower it to reach the runs and the integer variant).
fn copy_with(
    rec: &mut Recorder<'_>,
    src: &Tensor,
    sv: &Strided,
    dst: &Tensor,
    dv: &Strided,
    shape: &[usize],
    float_max: usize,
) -> Result<()> {
    let op = "copy";
    if shape.len() > DIMS || sv.strides.len() != shape.len() || dv.strides.len() != shape.len() {
        return Err(GpuError::Invalid { op, detail: format!("views must match the {}-D shape (at most {DIMS}-D)", shape.len()) });
    }
    if shape.contains(&0) {
        return Ok(());
    }
    if sv.last_index(shape) >= src.numel() || dv.last_index(shape) >= dst.numel() {
        return Err(shape_err(op, format!("view {shape:?} reaches past source {:?} or destination {:?}", src.shape(), dst.shape())));
    }
    if src.buffer_id() == dst.buffer_id() {
        return Err(GpuError::Invalid { op, detail: "source and destination must be different tensors".into() });
    }
    let dims = folded(shape, &sv.strides, &dv.strides);
    if let [(n, 1, 1)] = dims[..] {
        // One contiguous run: a buffer copy, no dispatch.
        return rec.copy(src, sv.offset as u64 * 4, dst, dv.offset as u64 * 4, n as u64 * 4);
    }
    // Runs of four: the innermost dimension contiguous on both sides and a
    // multiple of 4, every other stride and both offsets whole vec4s.
    let inner = dims[dims.len() - 1];
    let runs = inner.0.is_multiple_of(4)
        && (inner.1, inner.2) == (1, 1)
        && dims.iter().rev().skip(1).all(|&(_, xs, os)| xs.is_multiple_of(4) && os.is_multiple_of(4))
        && sv.offset.is_multiple_of(4)
        && dv.offset.is_multiple_of(4);
    let (entry, unit) = if runs { ("main4", 4) } else { ("main", 1) };
    // In vec4s for main4: the innermost run (the only dimension of stride 1) is
    // a quarter as long, every other stride a quarter as large.
    let dims: Vec<(usize, usize, usize)> = match runs {
        true => dims.iter().map(|&(n, xs, os)| if (xs, os) == (1, 1) { (n / 4, 1, 1) } else { (n, xs / 4, os / 4) }).collect(),
        false => dims,
    };
    let mut p = Params {
        shape: [[1; 4]; 2],
        x_stride: [[0; 4]; 2],
        o_stride: [[0; 4]; 2],
        total: 0,
        x_off: (sv.offset / unit) as u32,
        o_off: (dv.offset / unit) as u32,
        ndims: dims.len() as u32,
        inv: [[1.0; 4]; 2],
    };
    let pad = DIMS - dims.len();
    for (d, &(size, xs, os)) in dims.iter().enumerate() {
        let (q, r) = ((pad + d) / 4, (pad + d) % 4);
        p.shape[q][r] = size as u32;
        p.x_stride[q][r] = xs as u32;
        p.o_stride[q][r] = os as u32;
        p.inv[q][r] = 1.0 / size as f32;
    }
    let total: usize = shape.iter().product::<usize>() / unit;
    // Past 2^24 elements, runs along the outermost dimension that stay below
    // it keep the float division (an integer division is a variant, and
    // scalar on CPU drivers); only where one step of it is already past, the
    // integer variant.
    let (outer, oxs, oos) = dims[0];
    let step = total / outer;
    let run = if total > float_max && step <= float_max { float_max / step } else { outer };
    let key = KernelKey::new(&SHADER, entry).with("INT_DIV", (run * step > float_max) as u32);
    let (q0, r0) = (pad / 4, pad % 4);
    let mut o0 = 0;
    while o0 < outer {
        let n = run.min(outer - o0);
        p.shape[q0][r0] = n as u32;
        p.inv[q0][r0] = 1.0 / n as f32;
        p.x_off = ((sv.offset / unit) + o0 * oxs) as u32;
        p.o_off = ((dv.offset / unit) + o0 * oos) as u32;
        p.total = (n * step) as u32;
        let groups = grid_1d(rec, n * step)?;
        rec.dispatch(&SHADER, &key, &p, &[src.into(), dst.into()], groups)?;
        o0 += n;
    }
    Ok(())
}

/// Copies up to this many elements (or vec4s) divide their index in float
/// arithmetic (`div_small` in common.wgsl).
const FLOAT_DIV_MAX: usize = 1 << 24;

/// Records `out = x.permute(perm)` (`out` already has the permuted shape).
pub fn permute(rec: &mut Recorder<'_>, x: &Tensor, perm: &[usize], out: &Tensor) -> Result<()> {
    let xs = x.shape();
    let mut seen = vec![false; xs.len()];
    if perm.len() != xs.len() || perm.iter().any(|&p| p >= xs.len() || std::mem::replace(&mut seen[p], true)) {
        return Err(GpuError::Invalid { op: "permute", detail: format!("{perm:?} is not a permutation of {} dimensions", xs.len()) });
    }
    let shape: Vec<usize> = perm.iter().map(|&p| xs[p]).collect();
    if out.shape() != shape.as_slice() {
        return Err(shape_err("permute", format!("output {:?} should be {shape:?}", out.shape())));
    }
    let xc = Strided::contiguous(xs);
    let sv = Strided { offset: 0, strides: perm.iter().map(|&p| xc.strides[p]).collect() };
    copy_strided(rec, x, &sv, out, &Strided::contiguous(&shape), &shape)
}

/// Records `out = x.narrow(dim, start, out.shape[dim])`.
pub fn slice(rec: &mut Recorder<'_>, x: &Tensor, dim: usize, start: usize, out: &Tensor) -> Result<()> {
    let xs = x.shape();
    let os = out.shape();
    let ok = dim < xs.len() && os.len() == xs.len() && (0..xs.len()).all(|d| d == dim || xs[d] == os[d]) && start + os[dim] <= xs[dim];
    if !ok {
        return Err(shape_err("slice", format!("{:?}[{dim}: {start}..] into {os:?}", xs)));
    }
    let mut sv = Strided::contiguous(xs);
    sv.offset = start * sv.strides[dim];
    copy_strided(rec, x, &sv, out, &Strided::contiguous(os), os)
}

/// Records `out = cat(inputs, dim)`: each input is written at its offset.
pub fn concat(rec: &mut Recorder<'_>, inputs: &[&Tensor], dim: usize, out: &Tensor) -> Result<()> {
    let os = out.shape();
    let mut at = 0;
    for t in inputs {
        let ts = t.shape();
        if ts.len() != os.len() || dim >= os.len() || (0..os.len()).any(|d| d != dim && ts[d] != os[d]) {
            return Err(shape_err("concat", format!("input {ts:?} does not fit output {os:?} along {dim}")));
        }
        at += ts[dim];
    }
    if at != os[dim] {
        return Err(shape_err("concat", format!("inputs sum to {at} along {dim}, output has {}", os[dim])));
    }
    let mut at = 0;
    for t in inputs {
        let mut dv = Strided::contiguous(os);
        dv.offset = at * dv.strides[dim];
        copy_strided(rec, t, &Strided::contiguous(t.shape()), out, &dv, t.shape())?;
        at += t.shape()[dim];
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::gpu::DType;
    use crate::ops::testutil::{gpu, rand_vec};
    use ndarray::{ArrayD, Axis, IxDyn, Slice};

    fn nd(shape: &[usize], v: Vec<f32>) -> ArrayD<f32> {
        ArrayD::from_shape_vec(IxDyn(shape), v).unwrap()
    }

    #[test]
    fn dimensions_fold() {
        // Contiguous on both sides: one dimension.
        assert_eq!(folded(&[2, 3, 4], &[12, 4, 1], &[12, 4, 1]), [(24, 1, 1)]);
        // Size-1 dimensions drop; a transpose keeps two.
        assert_eq!(folded(&[1, 3, 1, 4], &[99, 1, 7, 3], &[12, 4, 4, 1]), [(3, 1, 4), (4, 3, 1)]);
        // A strided gather (1×1, stride 2): rows of every other pixel.
        assert_eq!(folded(&[1, 5, 1, 1, 3, 4], &[0, 64, 8, 1, 16, 2], &[60, 12, 12, 12, 4, 1]), [(5, 64, 12), (3, 16, 4), (4, 2, 1)]);
        assert_eq!(folded(&[1, 1], &[5, 1], &[1, 1]), [(1, 0, 0)]);
    }

    #[test]
    fn float_division_with_one_correction_is_exact_below_2_pow_24() {
        // As `div_small` in shaders/common.wgsl, in the same f32 arithmetic.
        let div_small = |n: u32, size: u32| {
            let q = (n as f32 * (1.0 / size as f32)) as u32;
            let r = n as i64 - (q as i64 * size as i64);
            if r < 0 {
                q - 1
            } else if r >= size as i64 {
                q + 1
            } else {
                q
            }
        };
        let mut n = 0u32;
        let mut step = 1u32;
        while n <= 1 << 24 {
            for size in (1..=300).chain([383, 1024, 4095, 65537, 1 << 23, (1 << 24) - 1, 1 << 24]) {
                for m in [n, n.saturating_sub(1), (n / size) * size, (n / size) * size + size - 1] {
                    if m <= 1 << 24 {
                        assert_eq!(div_small(m, size), m / size, "{m} / {size}");
                    }
                }
            }
            n += step;
            step = step * 5 / 4 + 1;
        }
    }

    #[test]
    fn copies_above_2_pow_24_elements_run_in_steps() {
        // The float division holds below 2^24 elements: larger copies run in
        // steps of the outermost dimension below it, or divide as integers
        // where one step is already past it (a lowered limit reaches both).
        let Some(g) = gpu() else { return };
        let (r, c) = (3usize, (1 << 24) / 3 + 5);
        let x: Vec<f32> = (0..r * c).map(|i| i as f32).collect();
        let tx = g.upload(&[r, c], &x).unwrap();
        let out = g.empty(&[c, r], DType::F32).unwrap();
        let sv = Strided { offset: 0, strides: vec![1, c] };
        let want: Vec<f32> = (0..r * c).map(|i| x[(i % r) * c + i / r]).collect();
        // Two steps; sixteen, the last partial; one step past the limit.
        for float_max in [FLOAT_DIV_MAX, 1 << 20, 2] {
            g.write(&out, bytemuck::cast_slice(&vec![-1.0f32; r * c])).unwrap();
            let mut rec = g.recorder();
            copy_with(&mut rec, &tx, &sv, &out, &Strided::contiguous(&[c, r]), &[c, r], float_max).unwrap();
            rec.submit().unwrap();
            let got = g.read(&out).unwrap();
            let bad = got.iter().zip(&want).position(|(a, b)| a != b);
            assert_eq!(bad, None, "first wrong element, float division up to {float_max}");
        }
    }

    #[test]
    fn runs_of_four_and_their_edges() {
        // VPF's patchify (contiguous rows of 4 on both sides: vec4 runs), and
        // the same with the source one element off (no longer whole vec4s).
        let Some(g) = gpu() else { return };
        let (c, y, x, p) = (3usize, 8usize, 12usize, 4usize);
        let v = rand_vec(1 + c * y * x, 7);
        let tv = g.upload(&[1 + c * y * x], &v).unwrap();
        let shape = [y / p, x / p, c, p, p];
        for offset in [0usize, 1] {
            let out = g.empty(&shape, DType::F32).unwrap();
            let mut rec = g.recorder();
            let src = Strided { offset, strides: vec![p * x, p, y * x, x, 1] };
            copy_strided(&mut rec, &tv, &src, &out, &Strided::contiguous(&shape), &shape).unwrap();
            rec.submit().unwrap();
            let mut want = Vec::new();
            for ty in 0..y / p {
                for tx in 0..x / p {
                    for ci in 0..c {
                        for py in 0..p {
                            for px in 0..p {
                                want.push(v[offset + ci * y * x + (ty * p + py) * x + tx * p + px]);
                            }
                        }
                    }
                }
            }
            assert_eq!(g.read(&out).unwrap(), want, "offset {offset}");
        }
    }

    // Copies move bits: results must be exact.
    #[test]
    fn permute_slice_concat_exact() {
        let Some(g) = gpu() else { return };
        let shape = [2usize, 3, 5, 7, 1, 4];
        let x = rand_vec(shape.iter().product(), 1);
        let tx = g.upload(&shape, &x).unwrap();
        let perm = [3usize, 0, 5, 2, 4, 1];
        let pshape: Vec<usize> = perm.iter().map(|&p| shape[p]).collect();
        let out = g.empty(&pshape, DType::F32).unwrap();
        let mut rec = g.recorder();
        permute(&mut rec, &tx, &perm, &out).unwrap();
        rec.submit().unwrap();
        let want = nd(&shape, x.clone()).permuted_axes(IxDyn(&perm)).as_standard_layout().to_owned();
        assert_eq!(g.read(&out).unwrap(), want.into_raw_vec_and_offset().0);

        let sl = g.empty(&[2, 3, 2, 7, 1, 4], DType::F32).unwrap();
        let mut rec = g.recorder();
        slice(&mut rec, &tx, 2, 3, &sl).unwrap();
        rec.submit().unwrap();
        let want = nd(&shape, x.clone()).slice_axis(Axis(2), Slice::from(3..5)).as_standard_layout().to_owned();
        assert_eq!(g.read(&sl).unwrap(), want.into_raw_vec_and_offset().0);

        let a = rand_vec(2 * 3 * 4, 2);
        let b = rand_vec(2 * 5 * 4, 3);
        let ta = g.upload(&[2, 3, 4], &a).unwrap();
        let tb = g.upload(&[2, 5, 4], &b).unwrap();
        let cat = g.empty(&[2, 8, 4], DType::F32).unwrap();
        let mut rec = g.recorder();
        concat(&mut rec, &[&ta, &tb], 1, &cat).unwrap();
        rec.submit().unwrap();
        let want = ndarray::concatenate(Axis(1), &[nd(&[2, 3, 4], a).view(), nd(&[2, 5, 4], b).view()]).unwrap();
        assert_eq!(g.read(&cat).unwrap(), want.as_standard_layout().to_owned().into_raw_vec_and_offset().0);
    }

    #[test]
    fn out_of_range_views_are_errors() {
        let Some(g) = gpu() else { return };
        let x = g.empty(&[4, 4], DType::F32).unwrap();
        let o = g.empty(&[4, 3], DType::F32).unwrap();
        let mut rec = g.recorder();
        assert!(slice(&mut rec, &x, 1, 2, &o).is_err());
        assert!(permute(&mut rec, &x, &[0, 0], &o).is_err());
    }
}
