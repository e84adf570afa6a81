//! Deformable convolution (torchvision `deform_conv2d` semantics: v1, or v2
//! with a modulation mask), NCHW: `shaders/deform_conv.wgsl` builds the
//! deformable columns, then a matrix product with the weights per group.

use crate::gpu::gpu_params;

use super::conv::{dims4, Conv2d, ConvGeom};
use super::matmul::{Matmul, Region};
use super::{row_grid, shader, shape_err, window};
use crate::gpu::{DType, GpuError, KernelKey, Recorder, Result, ShaderSource, Tensor};

pub const SHADER: ShaderSource = shader!("deform_conv", Params);

gpu_params! {
pub(crate) struct Params {
    geom: ConvGeom,
    offset_groups: u32,
    n: u32,
}
}

/// Attributes: those of a convolution (activation included) plus the number
/// of offset groups (channel groups that share one offset field).
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct DeformConv2d {
    pub conv: Conv2d,
    pub offset_groups: usize,
}

impl DeformConv2d {
    // The layer's inputs, offsets, output and their geometry: each is needed.
    #[allow(clippy::too_many_arguments)]
    pub fn record(
        &self,
        rec: &mut Recorder<'_>,
        x: &Tensor,
        offset: &Tensor,
        mask: Option<&Tensor>,
        weight: &Tensor,
        bias: Option<&Tensor>,
        out: &Tensor,
    ) -> Result<()> {
        let op = "deform_conv2d";
        let c = &self.conv;
        let xd = dims4(op, "input", x)?;
        let wd = dims4(op, "weight", weight)?;
        let og = self.offset_groups;
        let g = c.groups;
        if g == 0 || og == 0 || xd[1] % g != 0 || xd[1] % og != 0 || wd[0] % g != 0 || wd[1] * g != xd[1] {
            return Err(GpuError::Invalid {
                op,
                detail: format!("groups {g} / offset groups {og} do not fit input {:?} and weight {:?}", x.shape(), weight.shape()),
            });
        }
        let (oh, ow) = c.out_hw(xd[2], xd[3], wd[2], wd[3]).ok_or_else(|| shape_err(op, "kernel does not fit the input".into()))?;
        let ksz = wd[2] * wd[3];
        let want_off = [xd[0], 2 * og * ksz, oh, ow];
        if offset.shape() != want_off {
            return Err(shape_err(op, format!("offset {:?} should be {want_off:?}", offset.shape())));
        }
        if let Some(m) = mask {
            if m.shape() != [xd[0], og * ksz, oh, ow] {
                return Err(shape_err(op, format!("mask {:?} should be {:?}", m.shape(), [xd[0], og * ksz, oh, ow])));
            }
        }
        if out.shape() != [xd[0], wd[0], oh, ow] || bias.is_some_and(|b| b.numel() != wd[0]) {
            return Err(shape_err(
                op,
                format!("output {:?} should be {:?} (bias {} elements)", out.shape(), [xd[0], wd[0], oh, ow], wd[0]),
            ));
        }
        // Columns by rows of output pixels by (offset group, tap).
        let groups = row_grid(rec, op, ow, oh, og * ksz)?;
        let npx = oh * ow;
        let rows = xd[1] * ksz;
        let cols = rec.gpu().empty(&[rows, npx], DType::F32)?;
        let key = KernelKey::new(&SHADER, "main").with("HAS_MASK", mask.is_some() as u32);
        let (mb, _) = match mask {
            Some(m) => window(rec, m, 0, m.numel()),
            None => window(rec, offset, 0, 1),
        };
        let gemm = Matmul::new().act(c.act);
        let (cout_g, k_g) = (wd[0] / g, wd[1] * ksz);
        for n in 0..xd[0] {
            let p = Params {
                geom: ConvGeom::new(xd, wd[0], (oh, ow), (wd[2], wd[3]), c.stride, c.padding, c.dilation, c.groups),
                offset_groups: og as u32,
                n: n as u32,
            };
            rec.dispatch(&SHADER, &key, &p, &[x.into(), offset.into(), mb, (&cols).into()], groups)?;
            for gi in 0..g {
                let r = Region {
                    a_start: gi * cout_g * k_g,
                    b_start: gi * k_g * npx,
                    c_start: (n * wd[0] + gi * cout_g) * npx,
                    m: cout_g,
                    k: k_g,
                    n: npx,
                    bias_rows: true,
                    bias_start: gi * cout_g,
                };
                gemm.record_region(rec, weight, &cols, bias, out, r)?;
            }
        }
        Ok(())
    }
}

/// CPU reference, written from the definition: every output sums, over its
/// input channels and taps, the bilinearly sampled input at the offset tap.
#[allow(clippy::too_many_arguments)]
pub fn deform_conv2d_ref(
    d: &DeformConv2d,
    x: &ndarray::Array4<f32>,
    offset: &ndarray::Array4<f32>,
    mask: Option<&ndarray::Array4<f32>>,
    w: &ndarray::Array4<f32>,
    bias: Option<&[f32]>,
) -> ndarray::Array4<f32> {
    let c = &d.conv;
    let (n, cin, h, wd) = x.dim();
    let (cout, cin_g, kh, kw) = w.dim();
    let (oh, ow) = c.out_hw(h, wd, kh, kw).unwrap();
    let sample = |b: usize, ch: usize, y: f64, xx: f64| -> f64 {
        if y <= -1.0 || y >= h as f64 || xx <= -1.0 || xx >= wd as f64 {
            return 0.0;
        }
        let (y0, x0) = (y.floor(), xx.floor());
        let mut v = 0.0;
        for (dy, dx) in [(0.0, 0.0), (0.0, 1.0), (1.0, 0.0), (1.0, 1.0)] {
            let (yy, xq) = (y0 + dy, x0 + dx);
            if yy >= 0.0 && xq >= 0.0 && (yy as usize) < h && (xq as usize) < wd {
                let wy = 1.0 - (y - yy).abs();
                let wx = 1.0 - (xx - xq).abs();
                v += wy * wx * x[[b, ch, yy as usize, xq as usize]] as f64;
            }
        }
        v
    };
    let cout_g = cout / c.groups;
    let per_og = cin / d.offset_groups;
    ndarray::Array4::from_shape_fn((n, cout, oh, ow), |(b, co, oy, ox)| {
        let g = co / cout_g;
        let mut acc = 0f64;
        for ci in 0..cin_g {
            let ch = g * cin_g + ci;
            let og = ch / per_og;
            for ky in 0..kh {
                for kx in 0..kw {
                    let k = ky * kw + kx;
                    let dy = offset[[b, og * 2 * kh * kw + 2 * k, oy, ox]] as f64;
                    let dx = offset[[b, og * 2 * kh * kw + 2 * k + 1, oy, ox]] as f64;
                    let y = (oy * c.stride[0] + ky * c.dilation[0]) as f64 - c.padding[0] as f64 + dy;
                    let xx = (ox * c.stride[1] + kx * c.dilation[1]) as f64 - c.padding[1] as f64 + dx;
                    let m = mask.map(|m| m[[b, og * kh * kw + k, oy, ox]] as f64).unwrap_or(1.0);
                    acc += w[[co, ci, ky, kx]] as f64 * m * sample(b, ch, y, xx);
                }
            }
        }
        c.act.apply((acc + bias.map(|bv| bv[co] as f64).unwrap_or(0.0)) as f32)
    })
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::ops::testutil::{assert_close, gpu, rand_vec};
    use crate::ops::Act;
    use ndarray::Array4;

    fn arr(s: (usize, usize, usize, usize), seed: u64, scale: f32) -> Array4<f32> {
        Array4::from_shape_vec(s, rand_vec(s.0 * s.1 * s.2 * s.3, seed).iter().map(|v| v * scale).collect()).unwrap()
    }

    fn run(d: DeformConv2d, xs: (usize, usize, usize, usize), cout: usize, k: usize, masked: bool, bias: bool, seed: u64) {
        let Some(g) = gpu() else { return };
        let (oh, ow) = d.conv.out_hw(xs.2, xs.3, k, k).unwrap();
        let x = arr(xs, seed, 1.0);
        // Offsets of a few pixels, reaching past the border.
        let off = arr((xs.0, 2 * d.offset_groups * k * k, oh, ow), seed + 1, 2.5);
        let mask = arr((xs.0, d.offset_groups * k * k, oh, ow), seed + 2, 1.0);
        let w = arr((cout, xs.1 / d.conv.groups, k, k), seed + 3, 1.0);
        let b = rand_vec(cout, seed + 4);
        let t = |a: &Array4<f32>| g.upload(&[a.dim().0, a.dim().1, a.dim().2, a.dim().3], a.as_slice().unwrap()).unwrap();
        let (tx, toff, tm, tw) = (t(&x), t(&off), t(&mask), t(&w));
        let tb = g.upload(&[cout], &b).unwrap();
        let out = g.empty(&[xs.0, cout, oh, ow], DType::F32).unwrap();
        let mut rec = g.recorder();
        d.record(&mut rec, &tx, &toff, masked.then_some(&tm), &tw, bias.then_some(&tb), &out).unwrap();
        rec.submit().unwrap();
        let want = deform_conv2d_ref(&d, &x, &off, masked.then_some(&mask), &w, bias.then_some(&b));
        // Columns then GEMM sums in another order than the f64 reference: 1e-4.
        assert_close(&format!("{d:?}"), &g.read(&out).unwrap(), want.as_slice().unwrap(), 1e-4);
    }

    #[test]
    fn offset_groups_masks_groups_batches() {
        let c = Conv2d::new().padding(1);
        run(DeformConv2d { conv: c, offset_groups: 4 }, (1, 8, 9, 11), 6, 3, false, false, 1);
        run(DeformConv2d { conv: c, offset_groups: 1 }, (2, 3, 7, 7), 5, 3, true, true, 2);
        run(DeformConv2d { conv: c.groups(2).act(Act::Relu), offset_groups: 2 }, (1, 4, 6, 8), 6, 3, false, true, 3);
        run(DeformConv2d { conv: Conv2d::new().stride(2).padding(2).dilation(2), offset_groups: 1 }, (1, 1, 13, 10), 1, 3, false, false, 4);
        // Rows wider than one workgroup of pixels.
        run(DeformConv2d { conv: c, offset_groups: 2 }, (1, 4, 3, 150), 3, 3, true, false, 5);
    }

    /// Zero offsets make a deformable convolution an ordinary one.
    #[test]
    fn zero_offsets_equal_plain_conv() {
        let Some(g) = gpu() else { return };
        let c = Conv2d::new().padding(1);
        let x = arr((1, 4, 8, 8), 7, 1.0);
        let w = arr((3, 4, 3, 3), 8, 1.0);
        let tx = g.upload(&[1, 4, 8, 8], x.as_slice().unwrap()).unwrap();
        let tw = g.upload(&[3, 4, 3, 3], w.as_slice().unwrap()).unwrap();
        let toff = g.upload(&[1, 18, 8, 8], &vec![0.0; 18 * 64]).unwrap();
        let out = g.empty(&[1, 3, 8, 8], DType::F32).unwrap();
        let mut rec = g.recorder();
        DeformConv2d { conv: c, offset_groups: 1 }.record(&mut rec, &tx, &toff, None, &tw, None, &out).unwrap();
        rec.submit().unwrap();
        let want = super::super::conv::conv2d_ref(&c, &x, &w, None, None);
        assert_close("deform with zero offsets", &g.read(&out).unwrap(), want.as_slice().unwrap(), 1e-5);
    }
}
