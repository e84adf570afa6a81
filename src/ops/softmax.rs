//! Softmax along an axis: `shaders/softmax.wgsl`.

use crate::gpu::gpu_params;

use super::{grid_1d, shader, shape_err};
use crate::gpu::{KernelKey, Recorder, Result, ShaderSource, Tensor};

pub const SHADER: ShaderSource = shader!("softmax", Params);

gpu_params! {
pub(crate) struct Params {
    outer: u32,
    axis: u32,
    inner: u32,
    _pad: u32,
}
}

/// `[outer, axis, inner]` sizes of `shape` around dimension `dim`.
pub fn split_at_axis(shape: &[usize], dim: usize) -> (usize, usize, usize) {
    (shape[..dim].iter().product(), shape[dim], shape[dim + 1..].iter().product())
}

/// Records `out = softmax(x, dim)`.
pub fn softmax(rec: &mut Recorder<'_>, x: &Tensor, dim: usize, out: &Tensor) -> Result<()> {
    if dim >= x.shape().len() || out.shape() != x.shape() || x.numel() == 0 {
        return Err(shape_err("softmax", format!("axis {dim} of {:?} into {:?}", x.shape(), out.shape())));
    }
    let (outer, axis, inner) = split_at_axis(x.shape(), dim);
    let p = Params { outer: outer as u32, axis: axis as u32, inner: inner as u32, _pad: 0 };
    let groups = grid_1d(rec, outer * inner)?;
    rec.dispatch(&SHADER, &KernelKey::new(&SHADER, "main"), &p, &[x.into(), out.into()], groups)
}

/// CPU reference (f64 accumulation).
pub fn softmax_ref(x: &[f32], shape: &[usize], dim: usize) -> Vec<f32> {
    let (outer, axis, inner) = split_at_axis(shape, dim);
    let mut out = vec![0f32; x.len()];
    for o in 0..outer {
        for i in 0..inner {
            let idx = |a: usize| (o * axis + a) * inner + i;
            let m = (0..axis).map(|a| x[idx(a)]).fold(f32::NEG_INFINITY, f32::max) as f64;
            let s: f64 = (0..axis).map(|a| (x[idx(a)] as f64 - m).exp()).sum();
            for a in 0..axis {
                out[idx(a)] = ((x[idx(a)] as f64 - m).exp() / s) as f32;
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
    fn every_axis() {
        let Some(g) = gpu() else { return };
        let shape = [3usize, 7, 5, 11];
        let x: Vec<f32> = rand_vec(shape.iter().product(), 9).iter().map(|v| v * 20.0).collect();
        let tx = g.upload(&shape, &x).unwrap();
        for dim in 0..4 {
            let out = g.empty(&shape, DType::F32).unwrap();
            let mut rec = g.recorder();
            softmax(&mut rec, &tx, dim, &out).unwrap();
            rec.submit().unwrap();
            // exp differs from libm by ulps; the sums are short: 1e-6.
            assert_close(&format!("softmax dim {dim}"), &g.read(&out).unwrap(), &softmax_ref(&x, &shape, dim), 1e-6);
        }
    }
}
