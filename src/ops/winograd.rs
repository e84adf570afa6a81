//! Winograd convolution of 3×3 layers at stride 1 under CPU tuning:
//! `shaders/winograd.wgsl` transforms each 4×4 output tile's 6×6 input
//! patch (Bᵀ d B), one batched matrix product per tile position
//! multiplies them by the transformed weights (U = G g Gᵀ, on the host, in
//! float64), and the output transform (Aᵀ M A) adds the epilogue. F(4×4, 3×3)
//! does 36 multiplies per tile and channel pair where the direct layer does
//! 144, and the product runs at the matrix kernel's rate (about twice the
//! direct 3×3 kernel's on lavapipe).
//!
//! Precision. F(4×4, 3×3) takes the points 0, 1, −1, 2, −1/2: of the usual
//! sets the one with the smallest error in float32 (2.6e-6 relative L2 at 512
//! input channels against 8.8e-7 for a direct sum in one order, 4.3e-6 with
//! ±2). [`error_bound`] is the componentwise bound the tests hold every
//! output to.

use crate::gpu::gpu_params;

use super::conv::{dims4, Conv2d};
use super::matmul::Matmul;
use super::{epilogue_flags, shader, window, Act};
use crate::gpu::{Binding, DType, Gpu, GpuError, KernelKey, Recorder, Result, ShaderSource, Tensor, Winograd};

pub const SHADER: ShaderSource = shader!("winograd", Params, ["texel_rows"]);

gpu_params! {
pub(crate) struct Params {
    /// Channels of the tensor a transform reads (input) or writes (output).
    c: u32,
    h: u32,
    w: u32,
    oh: u32,
    ow: u32,
    ph: u32,
    pw: u32,
    tiles_w: u32,
    /// The band: its first tile row, its tiles, and V's and M's columns
    /// (the tiles rounded up to whole vec4s).
    ty0: u32,
    band_tiles: u32,
    cols: u32,
    /// M's rows (every part's output channels) and the first of this part's.
    m_rows: u32,
    c0: u32,
    src_off: u32,
    res_off: u32,
    dst_off: u32,
    flags: u32,
    _pad0: u32,
    _pad1: u32,
    _pad2: u32,
}
}

/// `Params::flags` bit: the output's rows, its first element and the
/// residual's are whole vec4s, so the output transform stores each tile row
/// as one (`ROW4` in the shader).
const ROW4: u32 = 1 << 12;

/// Bytes of one band's V or M: bands of tile rows keep both within this
/// (and one binding) whatever the image size.
pub(crate) const BAND_BYTES: usize = 16 << 20;

/// Output and input pixels per tile side: F(4×4, 3×3).
const M: usize = 4;
const N: usize = 6;

/// G of F(4×4, 3×3) at the points 0, 1, −1, 2, −1/2 (rows: tile positions).
const G4: [[f64; 3]; 6] = [
    [1.0, 0.0, 0.0],
    [-1.0 / 3.0, -1.0 / 3.0, -1.0 / 3.0],
    [1.0 / 3.0, -1.0 / 3.0, 1.0 / 3.0],
    [1.0 / 15.0, 2.0 / 15.0, 4.0 / 15.0],
    [-16.0 / 15.0, 8.0 / 15.0, -4.0 / 15.0],
    [0.0, 0.0, 1.0],
];
/// Bᵀ and Aᵀ of F(4×4, 3×3), as the shader's `bt6` and `at6` apply them.
const BT4: [[f64; 6]; 6] = [
    [1.0, 1.5, -2.0, -1.5, 1.0, 0.0],
    [0.0, -1.0, -2.5, -0.5, 1.0, 0.0],
    [0.0, 1.0, 0.5, -2.5, 1.0, 0.0],
    [0.0, -0.5, -1.0, 0.5, 1.0, 0.0],
    [0.0, 2.0, -1.0, -2.0, 1.0, 0.0],
    [0.0, 1.0, 1.5, -2.0, -1.5, 1.0],
];
const AT4: [[f64; 6]; 4] =
    [[1.0, 1.0, 1.0, 1.0, 1.0, 0.0], [0.0, 1.0, -1.0, 2.0, -0.5, 0.0], [0.0, 1.0, 1.0, 4.0, 0.25, 0.0], [0.0, 1.0, -1.0, 8.0, -0.125, 1.0]];

/// Fewest input and output channels of a layer that takes Winograd. The
/// transforms cost a per-lane store for each of a tile's 36 values per input
/// channel (their loads are texels) and a per-lane load and store per output
/// channel (on lavapipe 25.0 about 100 instructions per eight lanes each: as
/// much as the product's multiplies at 64 channels), the product cin·cout
/// multiply-adds: measured against the direct kernel when both read their
/// inputs from storage buffers, 32→32 and 48→32 lose or tie, 48→48 and up
/// gain (1.4–2.4× from 128 channels).
pub const MIN_CHANNELS: usize = 48;

/// Whether a convolution with weights `dims` ([cout, cin/groups, kh, kw])
/// runs as Winograd on this device: CPU tuning (the broadcast matrix kernel),
/// 3×3 at stride 1, undilated, one group, input channels in whole vec4s (the
/// product's k), and at least [`MIN_CHANNELS`] in and out.
pub fn takes(gpu: &Gpu, dims: [usize; 4], conv: &Conv2d) -> bool {
    dims[2..] == [3, 3] && takes_channels(gpu, dims[1], dims[0], conv)
}

/// [`takes`] for 3×3 convolutions of `cin` input channels and `cout`
/// output channels in all (several sharing their input count together: the
/// product is one, the input transform is shared).
pub fn takes_channels(gpu: &Gpu, cin: usize, cout: usize, conv: &Conv2d) -> bool {
    let shape_ok = cin.is_multiple_of(4) && cin.min(cout) >= MIN_CHANNELS;
    let conv_ok = conv.stride == [1, 1] && conv.dilation == [1, 1] && conv.groups == 1;
    gpu.winograd() == Winograd::F4 && shape_ok && conv_ok && super::bcast_supported(gpu)
}

/// Transformed weights, [36, cout, cin] (position ξ = row · 6 + column of
/// G g Gᵀ), the left operands of the batched product.
pub struct WinogradWeights {
    tensor: Tensor,
    pub cout: usize,
    pub cin: usize,
}

impl WinogradWeights {
    /// U = G g Gᵀ of PyTorch-layout weights [cout, cin, 3, 3], computed in
    /// float64 and rounded once.
    pub fn transform(dims: [usize; 4], w: &[f32]) -> Vec<f32> {
        let [cout, cin, _, _] = dims;
        let n = N;
        let mut out = vec![0f32; n * n * cout * cin];
        for co in 0..cout {
            for ci in 0..cin {
                let tap = |ky: usize, kx: usize| w[((co * cin + ci) * 3 + ky) * 3 + kx] as f64;
                for x in 0..n {
                    let gx = G4[x];
                    for z in 0..n {
                        let gz = G4[z];
                        let mut u = 0f64;
                        for (ky, &a) in gx.iter().enumerate() {
                            for (kx, &b) in gz.iter().enumerate() {
                                u += a * tap(ky, kx) * b;
                            }
                        }
                        out[((x * n + z) * cout + co) * cin + ci] = u as f32;
                    }
                }
            }
        }
        out
    }

    pub fn upload(gpu: &Gpu, dims: [usize; 4], w: &[f32]) -> Result<WinogradWeights> {
        let data = Self::transform(dims, w);
        Ok(WinogradWeights { tensor: gpu.upload_texels(&[N * N, dims[0], dims[1]], &data)?, cout: dims[0], cin: dims[1] })
    }
}

/// 3×3 convolutions that read one input (a CenterPoint head's first layer
/// of every output): their transformed weights stacked along the output
/// channels, so the input transform and the product run once for all.
pub struct SharedWinograd {
    weights: WinogradWeights,
    couts: Vec<usize>,
}

impl SharedWinograd {
    /// Weights of each convolution in PyTorch layout, [cout_i, cin, 3, 3].
    pub fn upload(gpu: &Gpu, cin: usize, convs: &[(usize, &[f32])]) -> Result<SharedWinograd> {
        let total: usize = convs.iter().map(|c| c.0).sum();
        let n2 = N * N;
        let mut data = vec![0f32; n2 * total * cin];
        let mut c0 = 0;
        for &(cout, w) in convs {
            if w.len() != cout * cin * 9 {
                return Err(GpuError::Shape { op: "conv2d", detail: format!("{} weights for [{cout}, {cin}, 3, 3]", w.len()) });
            }
            let u = WinogradWeights::transform([cout, cin, 3, 3], w);
            for xi in 0..n2 {
                let dst = (xi * total + c0) * cin;
                data[dst..dst + cout * cin].copy_from_slice(&u[xi * cout * cin..(xi + 1) * cout * cin]);
            }
            c0 += cout;
        }
        let tensor = gpu.upload_texels(&[n2, total, cin], &data)?;
        Ok(SharedWinograd { weights: WinogradWeights { tensor, cout: total, cin }, couts: convs.iter().map(|c| c.0).collect() })
    }

    /// Records `outs[i] = act_i(conv_i(x) + bias_i)` for every convolution,
    /// all with `padding`.
    pub fn record(&self, rec: &mut Recorder<'_>, x: &Tensor, padding: [usize; 2], outs: &[(Option<&Tensor>, Act, &Tensor)]) -> Result<()> {
        let [.., h, w] = dims4("conv2d", "input", x)?;
        let conv = Conv2d { padding, ..Conv2d::default() };
        let out_hw =
            conv.out_hw(h, w, 3, 3).ok_or_else(|| GpuError::Shape { op: "conv2d", detail: format!("3×3 does not fit {h}×{w}") })?;
        if outs.len() != self.couts.len() {
            return Err(GpuError::Invalid {
                op: "conv2d",
                detail: format!("{} outputs for {} convolutions", outs.len(), self.couts.len()),
            });
        }
        let mut c0 = 0;
        let mut parts = Vec::with_capacity(outs.len());
        for (&cout, &(bias, act, out)) in self.couts.iter().zip(outs) {
            parts.push(Part { c0, cout, bias, res: None, act, out });
            c0 += cout;
        }
        record_parts(rec, x, &self.weights, padding, &parts, out_hw, BAND_BYTES)
    }
}

/// One output of [`record_parts`]: rows [c0, c0 + cout) of the product,
/// written as `act(y + bias + res)` into `out` ([n, cout, oh, ow]).
pub(crate) struct Part<'t> {
    pub c0: usize,
    pub cout: usize,
    pub bias: Option<&'t Tensor>,
    pub res: Option<&'t Tensor>,
    pub act: Act,
    pub out: &'t Tensor,
}

/// Records `out = act(conv(x, w) + bias + res)` for a convolution
/// [`takes`] accepted, the shapes already checked (`conv2d`'s `check`).
#[allow(clippy::too_many_arguments)]
pub(crate) fn record(
    conv: &Conv2d,
    rec: &mut Recorder<'_>,
    x: &Tensor,
    w: &WinogradWeights,
    bias: Option<&Tensor>,
    res: Option<&Tensor>,
    out: &Tensor,
    out_hw: (usize, usize),
) -> Result<()> {
    let part = Part { c0: 0, cout: w.cout, bias, res, act: conv.act, out };
    record_parts(rec, x, w, conv.padding, &[part], out_hw, BAND_BYTES)
}

/// Convolutions of one input by the rows of `w` (their weights stacked
/// along the output channels): one input transform and one product per band
/// for all of them, then one output transform per part.
pub(crate) fn record_parts(
    rec: &mut Recorder<'_>,
    x: &Tensor,
    w: &WinogradWeights,
    padding: [usize; 2],
    parts: &[Part<'_>],
    (oh, ow): (usize, usize),
    band_bytes: usize,
) -> Result<()> {
    let op = "conv2d";
    let [nb, cin, h, wi] = dims4(op, "input", x)?;
    let bad_bias = |q: &Part<'_>| q.bias.is_some_and(|t| t.numel() != q.cout);
    if cin != w.cin || parts.iter().any(|q| q.c0 + q.cout > w.cout || q.out.shape() != [nb, q.cout, oh, ow] || bad_bias(q)) {
        return Err(GpuError::Invalid {
            op,
            detail: format!("Winograd parts do not fit weights [{}, {}] and input {:?}", w.cout, w.cin, x.shape()),
        });
    }
    let rows = w.cout;
    let (m, positions) = (M, N * N);
    let (tiles_w, tiles_h) = (ow.div_ceil(m), oh.div_ceil(m));
    let max = rec.gpu().max_binding() as usize;
    let max_groups = rec.gpu().limits().max_compute_workgroups_per_dimension as usize;
    // One tile row's V or M (its columns rounded up to whole vec4s).
    let row_bytes = positions * cin.max(rows) * (tiles_w + 3) * 4;
    if row_bytes > max - 1024 {
        return Err(GpuError::BindingTooLarge { op, bytes: row_bytes as u64, limit: max as u64 });
    }
    if cin.max(rows) > max_groups {
        return Err(GpuError::Invalid { op, detail: format!("{} channels: more than {max_groups} workgroups", cin.max(rows)) });
    }
    let rows_per = (band_bytes.min(max - 1024) / row_bytes).clamp(1, tiles_h).min(max_groups);
    let x_img = cin * h * wi;
    let key_in = KernelKey::new(&SHADER, "input");
    let key_out = KernelKey::new(&SHADER, "output");
    for b in 0..nb {
        let (xb, x_off) = window(rec, x, b * x_img, x_img);
        let mut ty0 = 0;
        while ty0 < tiles_h {
            let band_rows = rows_per.min(tiles_h - ty0);
            let band_tiles = band_rows * tiles_w;
            let cols = band_tiles.next_multiple_of(4);
            let v = rec.gpu().empty(&[positions, cin, cols], DType::F32)?;
            let mm = rec.gpu().empty(&[positions, rows, cols], DType::F32)?;
            let mut p = Params {
                c: cin as u32,
                h: h as u32,
                w: wi as u32,
                oh: oh as u32,
                ow: ow as u32,
                ph: padding[0] as u32,
                pw: padding[1] as u32,
                tiles_w: tiles_w as u32,
                ty0: ty0 as u32,
                band_tiles: band_tiles as u32,
                cols: cols as u32,
                m_rows: rows as u32,
                c0: 0,
                src_off: x_off,
                res_off: 0,
                dst_off: 0,
                flags: 0,
                _pad0: 0,
                _pad1: 0,
                _pad2: 0,
            };
            let grid = |c: usize| [tiles_w.div_ceil(8) as u32, band_rows as u32, c as u32];
            rec.dispatch_at(&SHADER, &key_in, &p, &[(5, xb.texels()), (4, Binding::Whole(&v))], grid(cin))?;
            Matmul::new().record(rec, &w.tensor, &v, None, &mm)?;
            for q in parts {
                let o_img = q.cout * oh * ow;
                let (ob, out_off) = window(rec, q.out, b * o_img, o_img);
                let (bb, _) = match q.bias {
                    Some(t) => window(rec, t, 0, t.numel()),
                    None => window(rec, &mm, 0, 1),
                };
                let (rb, res_off) = match q.res {
                    Some(r) => window(rec, r, b * o_img, o_img),
                    None => window(rec, &mm, 0, 1),
                };
                p.c = q.cout as u32;
                p.c0 = q.c0 as u32;
                p.src_off = 0;
                p.res_off = res_off;
                p.dst_off = out_off;
                // Rows of whole vec4s: one store per tile row (ROW4 in the shader).
                let row4 = ow % 4 == 0 && out_off % 4 == 0 && res_off % 4 == 0;
                p.flags = epilogue_flags(q.bias.is_some(), q.res.is_some(), false, q.act) | if row4 { ROW4 } else { 0 };
                rec.dispatch_at(&SHADER, &key_out, &p, &[(1, Binding::Whole(&mm)), (2, bb), (3, rb), (4, ob)], grid(q.cout))?;
            }
            ty0 += band_rows;
        }
    }
    Ok(())
}

/// The componentwise bound on a Winograd output's error against the exact
/// convolution of the same float32 operands: with u = 2⁻²⁴ and γ_k = k·u/(1 − k·u),
/// |ŷ − y| ≤ γ_{cin + 4n + 4} · |Aᵀ| (Σ_ci |G||g||Gᵀ| ⊙ |Bᵀ||d||B|) |A|,
/// per output pixel of one tile (each transform is two products of at most n
/// terms, the weights' rounded once from float64, the product sums cin terms).
/// `x` is the padded input patch [cin][n][n], `w` the weights [cin][3][3].
pub fn error_bound(x: &[f64], w: &[f64], cin: usize) -> Vec<f64> {
    let (m, n) = (M, N);
    let abs_mat = |rows: usize, cols: usize, f: &dyn Fn(usize, usize) -> f64| -> Vec<f64> {
        (0..rows * cols).map(|i| f(i / cols, i % cols).abs()).collect()
    };
    let g = abs_mat(n, 3, &|i, k| G4[i][k]);
    let bt = abs_mat(n, n, &|i, k| BT4[i][k]);
    let at = abs_mat(m, n, &|i, k| AT4[i][k]);
    // |A|ᵀ-style products of absolute values, [rows × inner] · [inner × cols].
    let mul = |a: &[f64], b: &[f64], r: usize, k: usize, c: usize| -> Vec<f64> {
        let mut o = vec![0f64; r * c];
        for i in 0..r {
            for j in 0..c {
                o[i * c + j] = (0..k).map(|q| a[i * k + q] * b[q * c + j]).sum();
            }
        }
        o
    };
    let tr = |a: &[f64], r: usize, c: usize| -> Vec<f64> { (0..r * c).map(|i| a[(i % r) * c + i / r]).collect() };
    let mut acc = vec![0f64; n * n];
    for ci in 0..cin {
        let gw: Vec<f64> = w[ci * 9..ci * 9 + 9].iter().map(|v| v.abs()).collect();
        let u = mul(&mul(&g, &gw, n, 3, 3), &tr(&g, n, 3), n, 3, n);
        let d: Vec<f64> = x[ci * n * n..(ci + 1) * n * n].iter().map(|v| v.abs()).collect();
        let v = mul(&mul(&bt, &d, n, n, n), &tr(&bt, n, n), n, n, n);
        for (a, (p, q)) in acc.iter_mut().zip(u.iter().zip(&v)) {
            *a += p * q;
        }
    }
    let y = mul(&mul(&at, &acc, m, n, n), &tr(&at, m, n), m, n, m);
    let k = (cin + 4 * n + 4) as f64 * f64::from(f32::EPSILON) / 2.0;
    let gamma = k / (1.0 - k);
    y.iter().map(|v| gamma * v).collect()
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::ops::conv::{conv2d_ref, ConvWeights};
    use crate::ops::testutil::{assert_close, gpu, rand_vec};
    use crate::ops::Act;
    use ndarray::Array4;

    /// The test device where it runs the broadcast kernels (CPU tuning).
    fn device() -> Option<&'static Gpu> {
        gpu().filter(|g| super::super::bcast_supported(g))
    }

    /// The transform matrices compute correlation exactly: for every basis
    /// weight and input, Aᵀ((G g) ⊙ (Bᵀ d)) is the 1-D correlation.
    #[test]
    #[allow(clippy::needless_range_loop)] // indices as in the formula
    fn transforms_compute_correlation() {
        for i in 0..M {
            for k in 0..3 {
                for t in 0..N {
                    let s: f64 = (0..N).map(|xi| AT4[i][xi] * G4[xi][k] * BT4[xi][t]).sum();
                    let want = if t == i + k { 1.0 } else { 0.0 };
                    assert!((s - want).abs() < 1e-12, "output {i}, tap {k}, input {t}: {s}");
                }
            }
        }
    }

    struct Case {
        n: usize,
        cin: usize,
        cout: usize,
        h: usize,
        w: usize,
        pad: usize,
        bias: bool,
        res: bool,
        act: Act,
    }

    /// GPU against the direct CPU reference: the relative L2 error at float32
    /// scale, and without an epilogue every output within the componentwise
    /// bound of the float64 sum. `band_bytes` None: through `conv2d`, which
    /// must choose Winograd for the shape.
    fn run(c: Case, seed: u64, band_bytes: Option<usize>) {
        let Some(g) = device() else { return };
        let conv = Conv2d::new().padding(c.pad).act(c.act);
        let (oh, ow) = conv.out_hw(c.h, c.w, 3, 3).unwrap();
        let xa = Array4::from_shape_vec((c.n, c.cin, c.h, c.w), rand_vec(c.n * c.cin * c.h * c.w, seed)).unwrap();
        let wa = Array4::from_shape_vec((c.cout, c.cin, 3, 3), rand_vec(c.cout * c.cin * 9, seed + 1)).unwrap();
        let bias = rand_vec(c.cout, seed + 2);
        let ra = Array4::from_shape_vec((c.n, c.cout, oh, ow), rand_vec(c.n * c.cout * oh * ow, seed + 3)).unwrap();
        let dims = [c.cout, c.cin, 3, 3];
        let tx = g.upload(&[c.n, c.cin, c.h, c.w], xa.as_slice().unwrap()).unwrap();
        let tb = g.upload(&[c.cout], &bias).unwrap();
        let tr = g.upload(&[c.n, c.cout, oh, ow], ra.as_slice().unwrap()).unwrap();
        let out = g.empty(&[c.n, c.cout, oh, ow], DType::F32).unwrap();
        let mut rec = g.recorder();
        let (b, r) = (c.bias.then_some(&tb), c.res.then_some(&tr));
        match band_bytes {
            None => {
                let cw = ConvWeights::upload_for(g, dims, 1, wa.as_slice().unwrap(), Some(&conv)).unwrap();
                assert!(cw.runs_winograd(), "{dims:?} should take Winograd");
                conv.record(&mut rec, &tx, &cw, b, r, &out).unwrap();
            }
            Some(bytes) => {
                let ww = WinogradWeights::upload(g, dims, wa.as_slice().unwrap()).unwrap();
                let part = Part { c0: 0, cout: c.cout, bias: b, res: r, act: c.act, out: &out };
                record_parts(&mut rec, &tx, &ww, conv.padding, &[part], (oh, ow), bytes).unwrap();
            }
        }
        rec.submit().unwrap();
        let got = g.read(&out).unwrap();
        let want = conv2d_ref(&conv, &xa, &wa, c.bias.then_some(&bias[..]), c.res.then_some(&ra));
        let label = format!("{}×{}→{} {}×{} pad {}", c.n, c.cin, c.cout, c.h, c.w, c.pad);
        assert_close(&label, &got, want.as_slice().unwrap(), 2e-5);
        if c.act != Act::None || c.res || c.bias {
            return;
        }
        let (m, n) = (M, N);
        for b in 0..c.n {
            for co in 0..c.cout {
                let wv: Vec<f64> = (0..c.cin * 9).map(|i| wa[[co, i / 9, i % 9 / 3, i % 3]] as f64).collect();
                for ty in 0..oh.div_ceil(m) {
                    for tx_ in 0..ow.div_ceil(m) {
                        let mut patch = vec![0f64; c.cin * n * n];
                        for ci in 0..c.cin {
                            for i in 0..n {
                                for j in 0..n {
                                    let (iy, ix) = ((ty * m + i) as isize - c.pad as isize, (tx_ * m + j) as isize - c.pad as isize);
                                    if iy >= 0 && ix >= 0 && (iy as usize) < c.h && (ix as usize) < c.w {
                                        patch[(ci * n + i) * n + j] = xa[[b, ci, iy as usize, ix as usize]] as f64;
                                    }
                                }
                            }
                        }
                        let bound = error_bound(&patch, &wv, c.cin);
                        for i in 0..m {
                            for j in 0..m {
                                let (oy, ox) = (ty * m + i, tx_ * m + j);
                                if oy >= oh || ox >= ow {
                                    continue;
                                }
                                let exact: f64 = (0..c.cin * 9).map(|q| wv[q] * patch[((q / 9) * n + i + q % 9 / 3) * n + j + q % 3]).sum();
                                let e = (got[((b * c.cout + co) * oh + oy) * ow + ox] as f64 - exact).abs();
                                let lim = bound[i * m + j];
                                assert!(e <= lim, "{label}: output ({b}, {co}, {oy}, {ox}) off by {e:.3e}, bound {lim:.3e}");
                            }
                        }
                    }
                }
            }
        }
    }

    fn plain(n: usize, cin: usize, cout: usize, h: usize, w: usize, pad: usize) -> Case {
        Case { n, cin, cout, h, w, pad, bias: false, res: false, act: Act::None }
    }

    #[test]
    fn matches_direct_within_bound() {
        // Partial tiles on both sides, paddings 0–2, two images.
        run(plain(1, 16, 24, 13, 19, 1), 1, Some(BAND_BYTES));
        run(plain(2, 8, 16, 9, 6, 1), 2, Some(BAND_BYTES));
        run(plain(1, 4, 16, 12, 8, 0), 3, Some(BAND_BYTES));
        run(plain(1, 12, 3, 7, 7, 2), 4, Some(BAND_BYTES));
        // Widths of whole vec4s: each tile row stored as one (ROW4), the
        // last tile row partial.
        run(plain(2, 8, 16, 10, 12, 1), 5, Some(BAND_BYTES));
        run(plain(1, 8, 12, 14, 18, 0), 6, Some(BAND_BYTES));
    }

    #[test]
    fn epilogue_bias_residual_activation() {
        for act in [Act::Relu, Act::Gelu, Act::Sigmoid] {
            run(Case { n: 2, cin: 8, cout: 16, h: 11, w: 10, pad: 1, bias: true, res: true, act }, 7, Some(BAND_BYTES));
        }
        run(Case { bias: true, ..plain(1, 8, 16, 11, 10, 1) }, 8, Some(BAND_BYTES));
        // The same with rows of whole vec4s (ROW4): the residual read and the
        // output written a tile row at a time.
        for act in [Act::None, Act::Relu, Act::Gelu, Act::Sigmoid] {
            run(Case { n: 2, cin: 8, cout: 16, h: 11, w: 16, pad: 1, bias: true, res: true, act }, 13, Some(BAND_BYTES));
        }
    }

    #[test]
    fn bands_of_tile_rows() {
        // 16→16 channels on 30×21 (8×6 tiles): a budget of three tile rows'
        // V runs bands of 3, 3 and 2 rows.
        let budget = 3 * N * N * 16 * (21usize.div_ceil(M) + 3) * 4;
        let c = Case { n: 2, cin: 16, cout: 16, h: 30, w: 21, pad: 1, bias: true, res: true, act: Act::Relu };
        run(c, 9, Some(budget));
        run(plain(1, 16, 16, 30, 21, 1), 10, Some(budget));
        let budget = 3 * N * N * 16 * (24usize.div_ceil(M) + 3) * 4;
        let c = Case { n: 1, cin: 16, cout: 16, h: 30, w: 24, pad: 1, bias: true, res: true, act: Act::Relu };
        run(c, 14, Some(budget));
    }

    #[test]
    fn conv2d_takes_it_from_the_channel_threshold() {
        let Some(g) = device() else { return };
        if g.winograd() != Winograd::F4 {
            return;
        }
        // Through Conv2d::record, with its epilogue, at the threshold.
        let c = Case { n: 1, cin: 48, cout: 48, h: 10, w: 9, pad: 1, bias: true, res: true, act: Act::Relu };
        run(c, 11, None);
        run(plain(1, 48, 64, 6, 11, 1), 12, None);
        let takes = |dims: [usize; 4], conv: Conv2d| takes(g, dims, &conv);
        let c3 = Conv2d::new().padding(1);
        assert!(takes([48, 48, 3, 3], c3));
        assert!(!takes([32, 48, 3, 3], c3), "fewer output channels than the threshold");
        assert!(!takes([48, 32, 3, 3], c3), "fewer input channels than the threshold");
        assert!(!takes([64, 50, 3, 3], c3), "input channels not whole vec4s");
        assert!(!takes([64, 64, 3, 3], c3.stride(2)));
        assert!(!takes([64, 64, 3, 3], c3.dilation(2)));
        assert!(!takes([64, 64, 1, 1], Conv2d::new()));
    }

    #[test]
    fn shared_input_fans_out_to_each_convolution() {
        // Three convolutions of one input (8 → 16, 3, 24 channels) with their
        // own biases and activations: one input transform and product.
        let Some(g) = device() else { return };
        let (cin, h, w) = (8, 13, 10);
        let xa = Array4::from_shape_vec((1, cin, h, w), rand_vec(cin * h * w, 20)).unwrap();
        let tx = g.upload(&[1, cin, h, w], xa.as_slice().unwrap()).unwrap();
        let specs = [(16usize, Act::Relu, true), (3, Act::None, false), (24, Act::Sigmoid, true)];
        let weights: Vec<Vec<f32>> = specs.iter().enumerate().map(|(i, s)| rand_vec(s.0 * cin * 9, 21 + i as u64)).collect();
        let biases: Vec<Vec<f32>> = specs.iter().enumerate().map(|(i, s)| rand_vec(s.0, 31 + i as u64)).collect();
        let parts: Vec<(usize, &[f32])> = specs.iter().zip(&weights).map(|(s, w)| (s.0, &w[..])).collect();
        let fan = SharedWinograd::upload(g, cin, &parts).unwrap();
        let tb: Vec<Tensor> = biases.iter().map(|b| g.upload(&[b.len()], b).unwrap()).collect();
        let outs: Vec<Tensor> = specs.iter().map(|s| g.empty(&[1, s.0, h, w], DType::F32).unwrap()).collect();
        let args: Vec<_> = specs.iter().zip(&tb).zip(&outs).map(|((s, b), o)| (s.2.then_some(b), s.1, o)).collect();
        let mut rec = g.recorder();
        fan.record(&mut rec, &tx, [1, 1], &args).unwrap();
        rec.submit().unwrap();
        for (i, s) in specs.iter().enumerate() {
            let conv = Conv2d::new().padding(1).act(s.1);
            let wa = Array4::from_shape_vec((s.0, cin, 3, 3), weights[i].clone()).unwrap();
            let want = conv2d_ref(&conv, &xa, &wa, s.2.then_some(&biases[i][..]), None);
            assert_close(&format!("part {i}"), &g.read(&outs[i]).unwrap(), want.as_slice().unwrap(), 2e-5);
        }
    }
}
