//! Layer normalisation over the last dimension: `shaders/layer_norm.wgsl`.

use crate::gpu::gpu_params;

use super::{grid_1d, shader, shape_err};
use crate::gpu::{KernelKey, Recorder, Result, ShaderSource, Tensor};

pub const SHADER: ShaderSource = shader!("layer_norm", Params);

gpu_params! {
pub(crate) struct Params {
    rows: u32,
    d: u32,
    eps: f32,
    _pad: u32,
}
}

/// Records `out = (x − mean) / sqrt(var + eps) · gamma + beta` per row.
pub fn layer_norm(rec: &mut Recorder<'_>, x: &Tensor, gamma: &Tensor, beta: &Tensor, eps: f32, out: &Tensor) -> Result<()> {
    let d = *x.shape().last().unwrap_or(&0);
    if d == 0 || gamma.numel() != d || beta.numel() != d || out.shape() != x.shape() {
        return Err(shape_err(
            "layer_norm",
            format!("x {:?}, weight {:?}, bias {:?}, out {:?}", x.shape(), gamma.shape(), beta.shape(), out.shape()),
        ));
    }
    let rows = x.numel() / d;
    let p = Params { rows: rows as u32, d: d as u32, eps, _pad: 0 };
    let groups = grid_1d(rec, rows)?;
    rec.dispatch(&SHADER, &KernelKey::new(&SHADER, "main"), &p, &[x.into(), gamma.into(), beta.into(), out.into()], groups)
}

/// CPU reference (f64).
pub fn layer_norm_ref(x: &[f32], d: usize, gamma: &[f32], beta: &[f32], eps: f32) -> Vec<f32> {
    x.chunks(d)
        .flat_map(|r| {
            let mean = r.iter().map(|&v| v as f64).sum::<f64>() / d as f64;
            let var = r.iter().map(|&v| (v as f64 - mean).powi(2)).sum::<f64>() / d as f64;
            let rstd = 1.0 / (var + eps as f64).sqrt();
            r.iter().enumerate().map(move |(i, &v)| ((v as f64 - mean) * rstd * gamma[i] as f64 + beta[i] as f64) as f32)
        })
        .collect()
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::gpu::DType;
    use crate::ops::testutil::{assert_close, gpu, rand_vec};

    #[test]
    fn rows_and_odd_widths() {
        let Some(g) = gpu() else { return };
        for (rows, d) in [(97usize, 256usize), (5, 1), (13, 33)] {
            let x: Vec<f32> = rand_vec(rows * d, 1).iter().map(|v| v * 3.0 + 1.5).collect();
            let gm = rand_vec(d, 2);
            let bt = rand_vec(d, 3);
            let tx = g.upload(&[rows, d], &x).unwrap();
            let tg = g.upload(&[d], &gm).unwrap();
            let tb = g.upload(&[d], &bt).unwrap();
            let out = g.empty(&[rows, d], DType::F32).unwrap();
            let mut rec = g.recorder();
            layer_norm(&mut rec, &tx, &tg, &tb, 1e-5, &out).unwrap();
            rec.submit().unwrap();
            // f32 sums against an f64 reference: 1e-5.
            assert_close(&format!("layer_norm {rows}x{d}"), &g.read(&out).unwrap(), &layer_norm_ref(&x, d, &gm, &bt, 1e-5), 1e-5);
        }
    }
}
