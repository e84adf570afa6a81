//! Transposed 2-D convolution, NCHW: `shaders/conv_transpose.wgsl`
//! (`torch.nn.ConvTranspose2d` semantics, groups and output padding included).

use crate::gpu::gpu_params;

use super::conv::{dims4, ConvGeom};
use super::{grid_1d, shader, shape_err, window, Act};
use crate::gpu::{GpuError, KernelKey, Recorder, Result, ShaderSource, Tensor};

pub const SHADER: ShaderSource = shader!("conv_transpose", Params);

gpu_params! {
pub(crate) struct Params {
    geom: ConvGeom,
    total: u32,
}
}

#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct ConvTranspose2d {
    pub stride: [usize; 2],
    pub padding: [usize; 2],
    pub output_padding: [usize; 2],
    pub dilation: [usize; 2],
    pub groups: usize,
    pub act: Act,
}

impl Default for ConvTranspose2d {
    fn default() -> Self {
        ConvTranspose2d { stride: [1, 1], padding: [0, 0], output_padding: [0, 0], dilation: [1, 1], groups: 1, act: Act::None }
    }
}

impl ConvTranspose2d {
    pub fn new() -> Self {
        Self::default()
    }
    pub fn stride(mut self, s: usize) -> Self {
        self.stride = [s, s];
        self
    }
    pub fn padding(mut self, p: usize) -> Self {
        self.padding = [p, p];
        self
    }
    pub fn act(mut self, a: Act) -> Self {
        self.act = a;
        self
    }

    /// `(in − 1)·s − 2p + d·(k − 1) + output_padding + 1`, or None when negative.
    pub fn out_hw(&self, h: usize, w: usize, kh: usize, kw: usize) -> Option<(usize, usize)> {
        let f = |i: usize, k: usize, a: usize| {
            let full = (i - 1) * self.stride[a] + self.dilation[a] * (k - 1) + self.output_padding[a] + 1;
            full.checked_sub(2 * self.padding[a]).filter(|&o| o > 0)
        };
        Some((f(h, kh, 0)?, f(w, kw, 1)?))
    }

    pub fn record(
        &self,
        rec: &mut Recorder<'_>,
        x: &Tensor,
        w: &Tensor,
        bias: Option<&Tensor>,
        res: Option<&Tensor>,
        out: &Tensor,
    ) -> Result<()> {
        let op = "conv_transpose2d";
        let xd = dims4(op, "input", x)?;
        let wd = dims4(op, "weight", w)?;
        let g = self.groups;
        if g == 0 || wd[0] != xd[1] || xd[1] % g != 0 {
            return Err(shape_err(
                op,
                format!("weight {:?} needs [cin={}, cout/groups, kh, kw] with groups {g} dividing cin", w.shape(), xd[1]),
            ));
        }
        if self.stride.contains(&0) || self.dilation.contains(&0) {
            return Err(GpuError::Invalid { op, detail: "stride and dilation must be positive".into() });
        }
        let cout = wd[1] * g;
        let (oh, ow) = self.out_hw(xd[2], xd[3], wd[2], wd[3]).ok_or_else(|| shape_err(op, "padding exceeds the output".into()))?;
        let want = [xd[0], cout, oh, ow];
        if out.shape() != want {
            return Err(shape_err(op, format!("output {:?} should be {want:?}", out.shape())));
        }
        if bias.is_some_and(|b| b.numel() != cout) || res.is_some_and(|r| r.shape() != want) {
            return Err(shape_err(op, format!("bias must have {cout} elements and residual shape {want:?}")));
        }
        let key = KernelKey::new(&SHADER, "main")
            .with("HAS_BIAS", bias.is_some() as u32)
            .with("HAS_RES", res.is_some() as u32)
            .with("ACT", self.act.code());
        let total = out.numel();
        let p = Params {
            geom: ConvGeom::new(xd, cout, (oh, ow), (wd[2], wd[3]), self.stride, self.padding, self.dilation, g),
            total: total as u32,
        };
        let (bb, _) = window(rec, bias.unwrap_or(w), 0, bias.map(|b| b.numel()).unwrap_or(1));
        let (rb, _) = window(rec, res.unwrap_or(w), 0, res.map(|r| r.numel()).unwrap_or(1));
        let groups = grid_1d(rec, total)?;
        rec.dispatch(&SHADER, &key, &p, &[x.into(), w.into(), bb, rb, out.into()], groups)
    }
}

/// CPU reference: scatter form (each input pixel spreads over the output), an
/// independent route to the same sums as the shader's gather.
pub fn conv_transpose2d_ref(
    c: &ConvTranspose2d,
    x: &ndarray::Array4<f32>,
    w: &ndarray::Array4<f32>,
    bias: Option<&[f32]>,
) -> ndarray::Array4<f32> {
    let (n, cin, h, wd) = x.dim();
    let (_, cout_g, kh, kw) = w.dim();
    let (oh, ow) = c.out_hw(h, wd, kh, kw).unwrap();
    let cin_g = cin / c.groups;
    let mut acc = ndarray::Array4::<f64>::zeros((n, cout_g * c.groups, oh, ow));
    for b in 0..n {
        for ci in 0..cin {
            let g = ci / cin_g;
            for iy in 0..h {
                for ix in 0..wd {
                    for ky in 0..kh {
                        for kx in 0..kw {
                            let oy = (iy * c.stride[0] + ky * c.dilation[0]) as isize - c.padding[0] as isize;
                            let ox = (ix * c.stride[1] + kx * c.dilation[1]) as isize - c.padding[1] as isize;
                            if oy < 0 || ox < 0 || oy as usize >= oh || ox as usize >= ow {
                                continue;
                            }
                            for co in 0..cout_g {
                                acc[[b, g * cout_g + co, oy as usize, ox as usize]] +=
                                    x[[b, ci, iy, ix]] as f64 * w[[ci, co, ky, kx]] as f64;
                            }
                        }
                    }
                }
            }
        }
    }
    let mut out = acc.mapv(|v| v as f32);
    for ((_, co, _, _), v) in out.indexed_iter_mut() {
        *v = c.act.apply(*v + bias.map(|b| b[co]).unwrap_or(0.0));
    }
    out
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::gpu::DType;
    use crate::ops::testutil::{assert_close, gpu, rand_vec};
    use ndarray::Array4;

    fn run(c: ConvTranspose2d, x: (usize, usize, usize, usize), cout: usize, k: usize, bias: bool, seed: u64) {
        let Some(g) = gpu() else { return };
        let xa = Array4::from_shape_vec(x, rand_vec(x.0 * x.1 * x.2 * x.3, seed)).unwrap();
        let wshape = (x.1, cout / c.groups, k, k);
        let wa = Array4::from_shape_vec(wshape, rand_vec(x.1 * (cout / c.groups) * k * k, seed + 1)).unwrap();
        let ba = rand_vec(cout, seed + 2);
        let (oh, ow) = c.out_hw(x.2, x.3, k, k).unwrap();
        let tx = g.upload(&[x.0, x.1, x.2, x.3], xa.as_slice().unwrap()).unwrap();
        let tw = g.upload(&[wshape.0, wshape.1, k, k], wa.as_slice().unwrap()).unwrap();
        let tb = g.upload(&[cout], &ba).unwrap();
        let out = g.empty(&[x.0, cout, oh, ow], DType::F32).unwrap();
        let mut rec = g.recorder();
        c.record(&mut rec, &tx, &tw, bias.then_some(&tb), None, &out).unwrap();
        rec.submit().unwrap();
        let want = conv_transpose2d_ref(&c, &xa, &wa, bias.then_some(&ba));
        // Different summation order (gather vs f64 scatter): 1e-4.
        assert_close(&format!("conv_transpose2d {c:?} {x:?}"), &g.read(&out).unwrap(), want.as_slice().unwrap(), 1e-4);
    }

    #[test]
    fn strides_padding_groups() {
        run(ConvTranspose2d::new().stride(2), (2, 5, 7, 9), 3, 2, true, 1);
        run(ConvTranspose2d::new().stride(4), (1, 3, 5, 6), 4, 4, false, 2);
        run(ConvTranspose2d::new().stride(2).padding(1).act(Act::Relu), (1, 4, 6, 5), 6, 3, true, 3);
        run(
            ConvTranspose2d { output_padding: [1, 1], groups: 2, ..ConvTranspose2d::new().stride(2).padding(1) },
            (1, 4, 5, 5),
            6,
            3,
            true,
            4,
        );
        run(ConvTranspose2d::new(), (1, 1, 4, 4), 1, 1, false, 5);
    }
}
