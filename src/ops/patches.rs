//! Patch gathering for convolutions whose kernel is no wider than their
//! stride and have no padding, and its inverse for transposed convolutions
//! of kernel = stride: `shaders/patches.wgsl`. The patches, laid out as
//! k1's input, make such a convolution one 1×1 convolution, and such a
//! transposed convolution is one matrix product followed by the pixel
//! shuffle; where rows are whole vec4s these move four pixels per
//! invocation instead of `copy_strided`'s one element.

use crate::gpu::gpu_params;

use super::conv::dims4;
use super::{plane_runs, row_grid, shader, shape_err};
use crate::gpu::{Gpu, GpuError, KernelKey, Recorder, Result, ShaderSource, Tensor};

pub const SHADER: ShaderSource = shader!("patches", Params);

gpu_params! {
pub(crate) struct Params {
    h: u32,
    w: u32,
    oh: u32,
    ow: u32,
    kh: u32,
    sh: u32,
    /// `main`: output pixels per feature (oh·ow rounded up to whole vec4s).
    p: u32,
    plane0: u32,
    /// Horizontal stride and kernel width (the shader's cases).
    s: u32,
    k: u32,
    _pad0: u32,
    _pad1: u32,
}
}

/// Whether [`gather`] takes a convolution of input `x` ([n, c, h, w]) with
/// kernel `k` and `stride` on this device: kernel width 1 or the stride,
/// stride 2 or 4 horizontally, input and output rows whole vec4s, input and
/// patches each within one binding.
pub fn fits(gpu: &Gpu, x: [usize; 4], k: [usize; 2], stride: [usize; 2]) -> bool {
    let [n, c, h, w] = x;
    let sw = stride[1];
    if !(matches!(sw, 2 | 4) && (k[1] == 1 || k[1] == sw) && k[0] >= 1 && stride[0] >= 1 && h >= k[0] && w >= k[1]) {
        return false;
    }
    let (oh, ow) = ((h - k[0]) / stride[0] + 1, (w - k[1]) / sw + 1);
    let patches = n * c * k[0] * k[1] * (oh * ow).next_multiple_of(4);
    let bindable = (n * c * h * w).max(patches) as u64 * 4 <= gpu.max_binding();
    w.is_multiple_of(4) && ow.is_multiple_of(4) && ow * sw <= w && bindable
}

/// Records `cols[b, (ci·kh + ky)·kw + kx, 0, oy·ow + ox] = x[b, ci, oy·sh + ky,
/// ox·sw + kx]` for `cols` [n, cin·kh·kw, 1, p] (see [`fits`]).
pub fn gather(rec: &mut Recorder<'_>, x: &Tensor, k: [usize; 2], stride: [usize; 2], cols: &Tensor) -> Result<()> {
    let op = "patches";
    let xd = dims4(op, "input", x)?;
    let [n, c, h, w] = xd;
    if !fits(rec.gpu(), xd, k, stride) {
        return Err(GpuError::Invalid { op, detail: format!("kernel {k:?} at stride {stride:?} on {xd:?} is not a vec4 patch gather") });
    }
    let (oh, ow) = ((h - k[0]) / stride[0] + 1, (w - k[1]) / stride[1] + 1);
    let p = (oh * ow).next_multiple_of(4);
    let want = [n, c * k[0] * k[1], 1, p];
    if cols.shape() != want {
        return Err(shape_err(op, format!("patches {:?} should be {want:?}", cols.shape())));
    }
    let params = Params {
        h: h as u32,
        w: w as u32,
        oh: oh as u32,
        ow: ow as u32,
        kh: k[0] as u32,
        sh: stride[0] as u32,
        p: p as u32,
        plane0: 0,
        s: stride[1] as u32,
        k: k[1] as u32,
        _pad0: 0,
        _pad1: 0,
    };
    per_planes(rec, op, "main", params, (x, cols), (ow / 4, oh), n * c)
}

/// Dispatches `entry` over `planes` planes of a grid of (quads, rows).
fn per_planes(
    rec: &mut Recorder<'_>,
    op: &'static str,
    entry: &'static str,
    mut params: Params,
    (src, dst): (&Tensor, &Tensor),
    (quads, rows): (usize, usize),
    planes: usize,
) -> Result<()> {
    let key = KernelKey::new(&SHADER, entry);
    plane_runs(rec, planes, |rec, p0, run| {
        params.plane0 = p0 as u32;
        rec.dispatch(&SHADER, &key, &params, &[src.into(), dst.into()], row_grid(rec, op, quads, rows, run)?)
    })
}

/// Whether [`shuffle`] takes a transposed convolution of kernel = stride `k`
/// to `cout` channels from an h×w input on this device: k 2 or 4, input rows
/// whole vec4s, the image within one binding.
pub fn shuffle_fits(gpu: &Gpu, k: [usize; 2], (h, w): (usize, usize), cout: usize) -> bool {
    let bindable = (cout * k[0] * k[1] * h * w) as u64 * 4 <= gpu.max_binding();
    matches!(k[1], 2 | 4) && k[0] >= 1 && w.is_multiple_of(4) && w > 0 && bindable
}

/// Records `out[co, iy·kh + ky, ix·kw + kx] = cols[(co·kh + ky)·kw + kx,
/// iy·w + ix]` for `cols` [cout·kh·kw, h·w] and `out` [1, cout, h·kh, w·kw]
/// (see [`shuffle_fits`]).
pub fn shuffle(rec: &mut Recorder<'_>, cols: &Tensor, k: [usize; 2], (h, w): (usize, usize), out: &Tensor) -> Result<()> {
    let op = "pixel shuffle";
    let [n, cout, oh, ow] = dims4(op, "output", out)?;
    if !shuffle_fits(rec.gpu(), k, (h, w), cout) || n != 1 || (oh, ow) != (h * k[0], w * k[1]) {
        return Err(GpuError::Invalid { op, detail: format!("kernel {k:?} from {h}x{w} into {:?} is not a vec4 shuffle", out.shape()) });
    }
    if cols.shape() != [cout * k[0] * k[1], h * w] {
        return Err(shape_err(op, format!("columns {:?} should be [{}, {}]", cols.shape(), cout * k[0] * k[1], h * w)));
    }
    let params = Params {
        h: h as u32,
        w: w as u32,
        oh: oh as u32,
        ow: ow as u32,
        kh: k[0] as u32,
        sh: k[0] as u32,
        p: 0,
        plane0: 0,
        s: k[1] as u32,
        k: k[1] as u32,
        _pad0: 0,
        _pad1: 0,
    };
    per_planes(rec, op, "shuffle", params, (cols, out), (w / 4, h), cout)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::gpu::DType;
    use crate::ops::copy::{copy_strided, Strided};
    use crate::ops::testutil::{gpu, rand_vec};

    /// Against the definition on the CPU and against `copy_strided`'s gather
    /// of the same view, exactly.
    fn run(x: [usize; 4], k: [usize; 2], stride: [usize; 2], seed: u64) {
        let Some(g) = gpu() else { return };
        assert!(fits(g, x, k, stride), "{x:?} {k:?} {stride:?}");
        let [n, c, h, w] = x;
        let (oh, ow) = ((h - k[0]) / stride[0] + 1, (w - k[1]) / stride[1] + 1);
        let (hw, feats) = (oh * ow, c * k[0] * k[1]);
        let p = hw.next_multiple_of(4);
        let xv = rand_vec(n * c * h * w, seed);
        let tx = g.upload(&x, &xv).unwrap();
        let mut want = vec![0f32; n * feats * p];
        for b in 0..n {
            for ci in 0..c {
                for ky in 0..k[0] {
                    for kx in 0..k[1] {
                        for oy in 0..oh {
                            for ox in 0..ow {
                                let f = (ci * k[0] + ky) * k[1] + kx;
                                want[(b * feats + f) * p + oy * ow + ox] =
                                    xv[((b * c + ci) * h + oy * stride[0] + ky) * w + ox * stride[1] + kx];
                            }
                        }
                    }
                }
            }
        }
        let fast = g.upload(&[n, feats, 1, p], &vec![0f32; n * feats * p]).unwrap();
        let slow = g.upload(&[n, feats, 1, p], &vec![0f32; n * feats * p]).unwrap();
        let mut rec = g.recorder();
        gather(&mut rec, &tx, k, stride, &fast).unwrap();
        let shape = [n, c, k[0], k[1], oh, ow];
        let src = Strided { offset: 0, strides: vec![c * h * w, h * w, w, 1, stride[0] * w, stride[1]] };
        let dst = Strided { offset: 0, strides: vec![feats * p, k[0] * k[1] * p, k[1] * p, p, ow, 1] };
        copy_strided(&mut rec, &tx, &src, &slow, &dst, &shape).unwrap();
        rec.submit().unwrap();
        let label = format!("{x:?} kernel {k:?} stride {stride:?}");
        assert_eq!(g.read(&fast).unwrap(), want, "{label}: against the definition");
        assert_eq!(g.read(&slow).unwrap(), want, "{label}: copy_strided");
    }

    #[test]
    fn kernel_equal_to_stride_and_strided_1x1() {
        // SECONDFPN's 4×4 at stride 4, a 2×2 at stride 2, 1×1 at stride 2 and 4,
        // two images.
        run([2, 3, 8, 16], [4, 4], [4, 4], 1);
        run([1, 5, 6, 8], [2, 2], [2, 2], 2);
        run([2, 4, 9, 8], [1, 1], [2, 2], 3);
        run([1, 3, 7, 16], [1, 1], [4, 4], 4);
    }

    #[test]
    fn pixel_shuffle_inverts_the_gather() {
        // Against the definition, and the gather of the shuffled image gives
        // the columns back.
        let Some(g) = gpu() else { return };
        for (cout, k, h, w, seed) in [(3usize, [2usize, 2usize], 5usize, 8usize, 5u64), (2, [4, 4], 3, 12, 6), (2, [1, 4], 2, 4, 7)] {
            let rows = cout * k[0] * k[1];
            let cv = rand_vec(rows * h * w, seed);
            let cols = g.upload(&[rows, h * w], &cv).unwrap();
            let (oh, ow) = (h * k[0], w * k[1]);
            let out = g.empty(&[1, cout, oh, ow], DType::F32).unwrap();
            let mut rec = g.recorder();
            shuffle(&mut rec, &cols, k, (h, w), &out).unwrap();
            rec.submit().unwrap();
            let got = g.read(&out).unwrap();
            let mut want = vec![0f32; cout * oh * ow];
            for co in 0..cout {
                for ky in 0..k[0] {
                    for kx in 0..k[1] {
                        for iy in 0..h {
                            for ix in 0..w {
                                want[(co * oh + iy * k[0] + ky) * ow + ix * k[1] + kx] =
                                    cv[((co * k[0] + ky) * k[1] + kx) * h * w + iy * w + ix];
                            }
                        }
                    }
                }
            }
            assert_eq!(got, want, "{cout} channels, kernel {k:?}, {h}x{w}");
            if k[0] == k[1] && fits(g, [1, cout, oh, ow], k, k) {
                let back = g.empty(&[1, rows, 1, h * w], DType::F32).unwrap();
                let mut rec = g.recorder();
                gather(&mut rec, &out, k, k, &back).unwrap();
                rec.submit().unwrap();
                assert_eq!(g.read(&back).unwrap(), cv, "gather of the shuffle, kernel {k:?}");
            }
        }
        assert!(!shuffle_fits(g, [2, 2], (3, 6), 1), "input rows not whole vec4s");
    }

    #[test]
    fn what_it_does_not_take() {
        let Some(g) = gpu() else { return };
        assert!(!fits(g, [1, 3, 8, 18], [1, 1], [2, 2]), "input rows not whole vec4s");
        assert!(!fits(g, [1, 3, 8, 12], [1, 1], [2, 2]), "output rows of 6");
        assert!(!fits(g, [1, 3, 8, 16], [3, 3], [2, 2]), "kernel wider than its stride");
        assert!(!fits(g, [1, 3, 8, 16], [1, 1], [1, 1]), "stride 1");
        assert!(!fits(g, [1, 3, 3, 16], [4, 4], [4, 4]), "kernel taller than the input");
        let big = g.max_binding() as usize / 4 / 64 + 1;
        assert!(!fits(g, [1, 64, big.div_ceil(16) * 4, 16], [1, 1], [2, 2]), "input past one binding");
        let x = g.empty(&[1, 3, 8, 12], DType::F32).unwrap();
        let cols = g.empty(&[1, 3, 1, 24], DType::F32).unwrap();
        let mut rec = g.recorder();
        assert!(gather(&mut rec, &x, [1, 1], [2, 2], &cols).unwrap_err().to_string().contains("not a vec4 patch gather"));
    }
}
