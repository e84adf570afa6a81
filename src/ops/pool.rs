//! Max and average pooling, NCHW: `shaders/pool.wgsl` (PyTorch semantics,
//! floor mode; average pooling counts padding like `count_include_pad=True`).

use crate::gpu::gpu_params;

use super::conv::dims4;
use super::{plane_runs, row_grid, shader, shape_err};
use crate::gpu::{GpuError, KernelKey, Recorder, Result, ShaderSource, Tensor};

pub const SHADER: ShaderSource = shader!("pool", Params);

gpu_params! {
pub(crate) struct Params {
    h: u32,
    w: u32,
    oh: u32,
    ow: u32,
    kh: u32,
    kw: u32,
    sh: u32,
    sw: u32,
    ph: u32,
    pw: u32,
    plane0: u32,
    _pad: u32,
}
}

#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum PoolKind {
    Max,
    Avg,
}

#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct Pool2d {
    pub kind: PoolKind,
    pub kernel: [usize; 2],
    pub stride: [usize; 2],
    pub padding: [usize; 2],
}

impl Pool2d {
    pub fn max(k: usize, s: usize, p: usize) -> Self {
        Pool2d { kind: PoolKind::Max, kernel: [k, k], stride: [s, s], padding: [p, p] }
    }
    pub fn avg(k: usize, s: usize, p: usize) -> Self {
        Pool2d { kind: PoolKind::Avg, kernel: [k, k], stride: [s, s], padding: [p, p] }
    }
    /// Average over the whole plane (`AdaptiveAvgPool2d(1)`).
    pub fn global_avg(h: usize, w: usize) -> Self {
        Pool2d { kind: PoolKind::Avg, kernel: [h, w], stride: [1, 1], padding: [0, 0] }
    }
    pub fn out_hw(&self, h: usize, w: usize) -> Option<(usize, usize)> {
        let f = |i: usize, a: usize| {
            let span = i + 2 * self.padding[a];
            (span >= self.kernel[a] && self.stride[a] > 0 && 2 * self.padding[a] <= self.kernel[a])
                .then(|| (span - self.kernel[a]) / self.stride[a] + 1)
        };
        Some((f(h, 0)?, f(w, 1)?))
    }

    pub fn record(&self, rec: &mut Recorder<'_>, x: &Tensor, out: &Tensor) -> Result<()> {
        let op = "pool2d";
        let xd = dims4(op, "input", x)?;
        let (oh, ow) = self
            .out_hw(xd[2], xd[3])
            .ok_or_else(|| GpuError::Invalid { op, detail: format!("{self:?} does not fit input {}x{}", xd[2], xd[3]) })?;
        let want = [xd[0], xd[1], oh, ow];
        if out.shape() != want {
            return Err(shape_err(op, format!("output {:?} should be {want:?}", out.shape())));
        }
        let mut p = Params {
            h: xd[2] as u32,
            w: xd[3] as u32,
            oh: oh as u32,
            ow: ow as u32,
            kh: self.kernel[0] as u32,
            kw: self.kernel[1] as u32,
            sh: self.stride[0] as u32,
            sw: self.stride[1] as u32,
            ph: self.padding[0] as u32,
            pw: self.padding[1] as u32,
            plane0: 0,
            _pad: 0,
        };
        // ResNet's max pool on rows of whole vec4s: four outputs per invocation.
        let stem = self.kind == PoolKind::Max
            && (self.kernel, self.stride, self.padding) == ([3, 3], [2, 2], [1, 1])
            && ow % 4 == 0
            && ow * 2 == xd[3];
        let (key, cols) = match stem {
            true => (KernelKey::new(&SHADER, "stem"), ow / 4),
            false => (KernelKey::new(&SHADER, "main").with("MODE", (self.kind == PoolKind::Avg) as u32), ow),
        };
        // Planes (batch · channels) in the grid's z.
        plane_runs(rec, xd[0] * xd[1], |rec, p0, run| {
            p.plane0 = p0 as u32;
            rec.dispatch(&SHADER, &key, &p, &[x.into(), out.into()], row_grid(rec, op, cols, oh, run)?)
        })
    }
}

/// CPU reference.
pub fn pool2d_ref(pool: &Pool2d, x: &ndarray::Array4<f32>) -> ndarray::Array4<f32> {
    let (n, c, h, w) = x.dim();
    let (oh, ow) = pool.out_hw(h, w).unwrap();
    ndarray::Array4::from_shape_fn((n, c, oh, ow), |(b, ch, oy, ox)| {
        let y0 = (oy * pool.stride[0]) as isize - pool.padding[0] as isize;
        let x0 = (ox * pool.stride[1]) as isize - pool.padding[1] as isize;
        let mut vals = Vec::new();
        for y in y0..y0 + pool.kernel[0] as isize {
            for xx in x0..x0 + pool.kernel[1] as isize {
                if y >= 0 && xx >= 0 && (y as usize) < h && (xx as usize) < w {
                    vals.push(x[[b, ch, y as usize, xx as usize]]);
                }
            }
        }
        match pool.kind {
            PoolKind::Max => vals.iter().cloned().fold(f32::NEG_INFINITY, f32::max),
            PoolKind::Avg => {
                let y1 = (y0 + pool.kernel[0] as isize).min((h + pool.padding[0]) as isize);
                let x1 = (x0 + pool.kernel[1] as isize).min((w + pool.padding[1]) as isize);
                vals.iter().map(|&v| v as f64).sum::<f64>() as f32 / ((y1 - y0) * (x1 - x0)) as f32
            }
        }
    })
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::gpu::DType;
    use crate::ops::testutil::{assert_close, gpu, rand_vec};

    fn run(pool: Pool2d, shape: (usize, usize, usize, usize), seed: u64) {
        let Some(g) = gpu() else { return };
        let xa = ndarray::Array4::from_shape_vec(shape, rand_vec(shape.0 * shape.1 * shape.2 * shape.3, seed)).unwrap();
        let (oh, ow) = pool.out_hw(shape.2, shape.3).unwrap();
        let tx = g.upload(&[shape.0, shape.1, shape.2, shape.3], xa.as_slice().unwrap()).unwrap();
        let out = g.empty(&[shape.0, shape.1, oh, ow], DType::F32).unwrap();
        let mut rec = g.recorder();
        pool.record(&mut rec, &tx, &out).unwrap();
        rec.submit().unwrap();
        let want = pool2d_ref(&pool, &xa);
        // Max is exact; average sums in another order than the f64 reference: 1e-5
        // still holds for windows this small (the sum order is fixed per window).
        assert_close(&format!("{pool:?} {shape:?}"), &g.read(&out).unwrap(), want.as_slice().unwrap(), 1e-5);
    }

    #[test]
    fn max_avg_global() {
        run(Pool2d::max(3, 2, 1), (2, 3, 17, 20), 1);
        // ResNet's max pool four outputs at a time (width a multiple of 8);
        // odd and even heights, a first quad at the padding.
        run(Pool2d::max(3, 2, 1), (2, 3, 17, 24), 7);
        run(Pool2d::max(3, 2, 1), (1, 2, 6, 8), 8);
        run(Pool2d::max(2, 2, 0), (1, 1, 7, 9), 2);
        run(Pool2d::avg(2, 2, 0), (1, 5, 8, 11), 3);
        run(Pool2d::avg(3, 2, 1), (1, 3, 9, 10), 4);
        run(Pool2d::global_avg(13, 21), (2, 7, 13, 21), 5);
    }

    #[test]
    fn planes_beyond_one_grid_dimension() {
        // More planes than workgroups along z: runs from p.plane0.
        let Some(g) = gpu() else { return };
        let planes = g.limits().max_compute_workgroups_per_dimension as usize + 5;
        run(Pool2d::max(3, 2, 1), (1, planes, 2, 3), 6);
    }
}
