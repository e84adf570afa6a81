//! Batched matrix multiply with optional transposes, bias and activation:
//! `shaders/matmul.wgsl`. Linear layers, attention scores (Q·Kᵀ) and
//! attention-weighted values (P·V) all go through here.

use bytemuck::Zeroable;

use crate::gpu::gpu_params;

use super::copy::{copy_strided, Strided};
use super::{bcast_groups, bcast_supported, div_ceil, epilogue_flags, shader, shape_err, texel_window, window, Act, CONTINUE, LAST};
use crate::gpu::{Binding, DType, GpuError, KernelKey, Recorder, Result, ShaderSource, Tensor, Tuning};

pub const SHADER: ShaderSource = shader!("matmul", Params);
/// The CPU drivers' kernel for untransposed products with k and n multiples
/// of 4 (rows of A shared by subgroup broadcast).
pub const BCAST_SHADER: ShaderSource = shader!("matmul_bcast", Params, ["bcast"]);

/// Rows per invocation and invocations per workgroup, as in the shader.
const TM: usize = 8;
const COLS_PER_GROUP: usize = 64 * 8;
/// The `wide` kernel: rows per block (one uniform window) and columns per
/// workgroup.
const WIDE_ROWS: usize = 16;
const WIDE_COLS_PER_GROUP: usize = 8 * 16;
/// One window: the shader's `array<vec4<f32>, 4096>`.
const WINDOW_BYTES: u64 = 65536;
const MAX_KC: usize = WINDOW_BYTES as usize / 4 / WIDE_ROWS;
/// Products at least this large (m·n·k, with m ≥ 16 and n ≥ 128) take the
/// wide kernel under CPU tuning; below it one dispatch of `main` wins. GPUs
/// always take `main` (wide workgroups, small register tiles).
const WIDE_MIN_WORK: usize = 1 << 20;

gpu_params! {
pub(crate) struct Params {
    m: u32,
    n: u32,
    k: u32,
    alpha: f32,
    lda: u32,
    ldb: u32,
    ldc: u32,
    a_batch: u32,
    b_batch: u32,
    c_batch: u32,
    a_off: u32,
    b_off: u32,
    c_off: u32,
    bias_off: u32,
    /// `wide` and `pack_blocks`: the K chunk of one window, the number of
    /// chunks, and bit 0: continue from the partial sums in C, bit 1: this is
    /// the last chunk (apply alpha, bias and the activation).
    kc: u32,
    chunks: u32,
    flags: u32,
    /// `matmul_bcast`: element offset of the residual, laid out as C.
    res_off: u32,
}
}

/// `matmul_bcast.wgsl` takes two steps of the sum per pass (its `LONG`
/// variant) for sums of at least `LONG_K` terms, where that is faster, and
/// only in products of at least `LONG_MACS` multiply-adds: the variant costs
/// a CPU driver about 2 s to compile, which smaller products (none of the
/// shipped model's) would take thousands of frames to repay.
const LONG_K: usize = 1024;
const LONG_MACS: usize = 1 << 29;

/// The tile of a `matmul_bcast.wgsl` workgroup: `rl` groups of 8 rows by
/// 32 columns, or 64 with `wide` (two texels of B per lane).
#[derive(Clone, Copy, Debug, PartialEq)]
struct BcastTile {
    rl: usize,
    wide: bool,
}

impl BcastTile {
    /// `LONG` products take 64 rows by 64 columns where rounding m and n up
    /// to 64 wastes at most 1/16 of either: each texel of B then feeds twice
    /// the rows, each of A twice the columns, and each broadcast value of A
    /// eight vectors of B instead of four, which halves the texel loads and
    /// broadcasts per multiply (1024³ about 3 % faster on lavapipe, Zen 3,
    /// with the rows alone, 12 % with both). Shorter sums keep 32×32: there
    /// the larger tile's fixed costs and waste outweigh it (64 rows made the
    /// shipped model's frame 8 % slower).
    fn new(m: usize, n: usize, long: bool) -> BcastTile {
        let fits = |len: usize| len >= 64 && len.div_ceil(64) * 64 - len <= len / 16;
        BcastTile { rl: if long && fits(m) { 8 } else { bcast_groups(m) }, wide: long && fits(n) }
    }

    /// Columns of C per workgroup.
    fn cols(self) -> usize {
        if self.wide {
            64
        } else {
            32
        }
    }
}

/// `matmul_bcast.wgsl`'s `flags` bit: workgroups run blocks of rows fastest.
const ROWS_FASTEST: u32 = 64;

/// What to compute: `C = act(alpha · op(A) · op(B) + bias)`.
#[derive(Clone, Copy, Debug)]
pub struct Matmul {
    pub trans_a: bool,
    pub trans_b: bool,
    pub alpha: f32,
    pub act: Act,
}

impl Default for Matmul {
    fn default() -> Self {
        Matmul { trans_a: false, trans_b: false, alpha: 1.0, act: Act::None }
    }
}

/// Splits `[.., r, c]` into (batch, r, c).
fn mat_dims(t: &Tensor) -> Option<(usize, usize, usize)> {
    let s = t.shape();
    (s.len() >= 2).then(|| (s[..s.len() - 2].iter().product(), s[s.len() - 2], s[s.len() - 1]))
}

impl Matmul {
    pub fn new() -> Self {
        Self::default()
    }
    pub fn trans_a(mut self, t: bool) -> Self {
        self.trans_a = t;
        self
    }
    pub fn trans_b(mut self, t: bool) -> Self {
        self.trans_b = t;
        self
    }
    pub fn alpha(mut self, a: f32) -> Self {
        self.alpha = a;
        self
    }
    pub fn act(mut self, a: Act) -> Self {
        self.act = a;
        self
    }

    /// `(batch, m, k, n, b_batched)` after checking that `a`, `b`, `bias` and
    /// `out` agree. `b` may have batch 1 and is then shared by every batch.
    fn check(&self, a: &Tensor, b: &Tensor, bias: Option<&Tensor>, out: &Tensor) -> Result<(usize, usize, usize, usize, bool)> {
        let op = "matmul";
        let (ba, ra, ca) = mat_dims(a).ok_or_else(|| shape_err(op, format!("A must be at least 2-D, got {:?}", a.shape())))?;
        let (bb, rb, cb) = mat_dims(b).ok_or_else(|| shape_err(op, format!("B must be at least 2-D, got {:?}", b.shape())))?;
        let (m, k) = if self.trans_a { (ca, ra) } else { (ra, ca) };
        let (k2, n) = if self.trans_b { (cb, rb) } else { (rb, cb) };
        if k != k2 {
            return Err(shape_err(
                op,
                format!(
                    "inner dimensions differ: A {:?} vs B {:?} (trans_a {}, trans_b {})",
                    a.shape(),
                    b.shape(),
                    self.trans_a,
                    self.trans_b
                ),
            ));
        }
        if bb != ba && bb != 1 {
            return Err(shape_err(op, format!("batch of B ({bb}) must be 1 or A's ({ba})")));
        }
        let (bo, mo, no) = mat_dims(out).ok_or_else(|| shape_err(op, format!("output must be at least 2-D, got {:?}", out.shape())))?;
        if (bo, mo, no) != (ba, m, n) {
            return Err(shape_err(op, format!("output {:?} should hold {ba}×{m}×{n}", out.shape())));
        }
        if let Some(bias) = bias {
            if bias.numel() != n {
                return Err(shape_err(op, format!("bias has {} elements, output has {n} columns", bias.numel())));
            }
        }
        if m == 0 || n == 0 || k == 0 {
            return Err(GpuError::Invalid { op, detail: format!("empty product {m}×{k}·{k}×{n}") });
        }
        Ok((ba, m, k, n, bb != 1))
    }

    /// Records `out = act(alpha·op(A)·op(B) + bias)`.
    ///
    /// Tensors larger than one storage binding are processed in windows of
    /// whole batches or of row blocks (A untransposed), each bound at an aligned
    /// offset; B must fit in one binding.
    pub fn record(&self, rec: &mut Recorder<'_>, a: &Tensor, b: &Tensor, bias: Option<&Tensor>, out: &Tensor) -> Result<()> {
        let (batch, m, k, n, b_batched) = self.check(a, b, bias, out)?;
        let max = rec.gpu().max_binding() as usize / 4;
        let fits = a.numel() + 64 <= max && b.numel() + 64 <= max && out.numel() + 64 <= max;
        if let Some((r, strides)) = self.whole_region(rec, fits, (batch, m, k, n, b_batched)) {
            return self.record_batched(rec, a, b, bias, None, out, r, batch, strides);
        }
        if fits && (self.trans_a || self.trans_b) && k % 4 == 0 && n % 4 == 0 && bcast_supported(rec.gpu()) {
            // A copy that transposes is cheaper than a kernel of its own
            // (compiled, on CPU drivers, for about a second per variant).
            let bn = if b_batched { batch } else { 1 };
            let a_t = self.trans_a.then(|| transposed(rec, a, batch, k, m)).transpose()?;
            let b_t = self.trans_b.then(|| transposed(rec, b, bn, n, k)).transpose()?;
            let plain = Matmul { trans_a: false, trans_b: false, ..*self };
            return plain.record(rec, a_t.as_ref().unwrap_or(a), b_t.as_ref().unwrap_or(b), bias, out);
        }
        if rec.gpu().tuning() == Tuning::Cpu
            && batch == 1
            && fits
            && m >= WIDE_ROWS
            && n >= WIDE_COLS_PER_GROUP
            && m * n * k >= WIDE_MIN_WORK
            && wide_supported(rec)
        {
            let b_vec4 = !self.trans_b && n % 4 == 0;
            let w = Wide {
                b,
                b_start: 0,
                ldb: if self.trans_b { k } else { n },
                b_vec4,
                bias,
                bias_rows: false,
                bias_start: 0,
                out,
                c_start: 0,
                n,
            };
            // A row-major A whose 16-row blocks fit a window is read in place.
            if !self.trans_a && k <= MAX_KC && k % 4 == 0 && a.buffer().size() >= WINDOW_BYTES {
                return self.record_wide(rec, LeftOperand::Rows { tensor: a, m, k }, w);
            }
            let blocks = Blocks::new(m, k);
            let packed = rec.gpu().empty(&[blocks.floats()], DType::F32)?;
            self.record_pack(rec, a, &blocks, &packed)?;
            return self.record_wide(rec, LeftOperand::Blocks { tensor: &packed, blocks }, w);
        }
        let key = KernelKey::new(&SHADER, "main")
            .with("TRANS_A", self.trans_a as u32)
            .with("TRANS_B", self.trans_b as u32)
            .with("HAS_BIAS", bias.is_some() as u32)
            .with("ACT", self.act.code())
            .with("B_VEC4", (!self.trans_b && n % 4 == 0 && (b_batched as usize * k * n).is_multiple_of(4)) as u32);
        let max = rec.gpu().max_binding() as usize / 4;
        let max_groups = rec.gpu().limits().max_compute_workgroups_per_dimension as usize;
        // Rows per window: everything if it fits, else as many rows as fit
        // (whole matrices when A is transposed, since its rows are not contiguous).
        let a_mat = m * k;
        let c_mat = m * n;
        let (rows_per, batches_per) = if (a.numel() + 64) <= max && (out.numel() + 64) <= max {
            (m, batch)
        } else if !self.trans_a {
            let r = ((max - 64) / k.max(n)).min(m).max(1);
            (r, 1)
        } else {
            let bpw = (max - 64) / a_mat.max(c_mat);
            if bpw == 0 {
                return Err(GpuError::BindingTooLarge {
                    op: "matmul",
                    bytes: (a_mat.max(c_mat) * 4) as u64,
                    limit: rec.gpu().max_binding(),
                });
            }
            (m, bpw.min(batch))
        };
        let rows_per = rows_per.min(max_groups * TM);
        let batches_per = batches_per.min(max_groups);
        let bias_t = bias.unwrap_or(b);
        let (bias_bind, _) = window(rec, bias_t, 0, if bias.is_some() { n } else { 1 });
        let mut b0 = 0;
        while b0 < batch {
            let nb = batches_per.min(batch - b0);
            let mut r0 = 0;
            while r0 < m {
                let nr = rows_per.min(m - r0);
                let (a_start, a_len) = if rows_per == m { (b0 * a_mat, nb * a_mat) } else { (b0 * a_mat + r0 * k, nr * k) };
                let (c_start, c_len) = if rows_per == m { (b0 * c_mat, nb * c_mat) } else { (b0 * c_mat + r0 * n, nr * n) };
                let (b_start, b_len) = if b_batched { (b0 * k * n, nb * k * n) } else { (0, k * n) };
                let (ab, a_off) = window(rec, a, a_start, a_len);
                let (bbind, b_off) = window(rec, b, b_start, b_len);
                let (cb, c_off) = window(rec, out, c_start, c_len);
                let p = Params {
                    m: nr as u32,
                    n: n as u32,
                    k: k as u32,
                    alpha: self.alpha,
                    lda: if self.trans_a { m } else { k } as u32,
                    ldb: if self.trans_b { k } else { n } as u32,
                    ldc: n as u32,
                    a_batch: a_mat as u32,
                    b_batch: if b_batched { k * n } else { 0 } as u32,
                    c_batch: c_mat as u32,
                    a_off,
                    b_off,
                    c_off,
                    bias_off: 0,
                    ..Params::zeroed()
                };
                let groups = [div_ceil(n, COLS_PER_GROUP), div_ceil(nr, TM), nb as u32];
                rec.dispatch(&SHADER, &key, &p, &[ab, bbind, bias_bind, cb], groups)?;
                r0 += nr;
            }
            b0 += nb;
        }
        Ok(())
    }
}

/// One product of matrices stored at element offsets of larger tensors, for
/// callers that slice their own operands (grouped convolution as GEMM).
#[derive(Clone, Copy, Debug)]
pub struct Region {
    pub a_start: usize,
    pub b_start: usize,
    pub c_start: usize,
    pub m: usize,
    pub k: usize,
    pub n: usize,
    /// Bias indexed by output row (a convolution's channels) instead of column.
    pub bias_rows: bool,
    pub bias_start: usize,
}

impl Matmul {
    /// Records `C = act(alpha·A·B + bias)` for row-major A (m×k) at
    /// `a_start`, B (k×n) at `b_start` and C (m×n) at `c_start` (no transposes).
    pub fn record_region(
        &self,
        rec: &mut Recorder<'_>,
        a: &Tensor,
        b: &Tensor,
        bias: Option<&Tensor>,
        out: &Tensor,
        r: Region,
    ) -> Result<()> {
        let (m, k, n) = (r.m, r.k, r.n);
        if self.trans_a || self.trans_b || m * k == 0 || n == 0 {
            return Err(GpuError::Invalid { op: "matmul", detail: "regions are untransposed and non-empty".into() });
        }
        let blen = if r.bias_rows { m } else { n };
        if r.a_start + m * k > a.numel()
            || r.b_start + k * n > b.numel()
            || r.c_start + m * n > out.numel()
            || bias.is_some_and(|t| r.bias_start + blen > t.numel())
        {
            return Err(shape_err("matmul", format!("region {r:?} reaches past its tensors")));
        }
        if k % 4 == 0 && n % 4 == 0 && [r.a_start, r.b_start, r.c_start].iter().all(|s| s % 4 == 0) && bcast_supported(rec.gpu()) {
            return self.record_batched(rec, a, b, bias, None, out, r, 1, [0, 0, 0]);
        }
        let b_vec4 = n % 4 == 0 && r.b_start.is_multiple_of(4);
        let key = KernelKey::new(&SHADER, "main")
            .with("HAS_BIAS", bias.is_some() as u32)
            .with("BIAS_ROWS", r.bias_rows as u32)
            .with("ACT", self.act.code())
            .with("B_VEC4", b_vec4 as u32);
        let (binds, p) = self.region_params(rec, a, b, bias, out, r, 1, [0, 0, 0]);
        let max_groups = rec.gpu().limits().max_compute_workgroups_per_dimension as usize;
        if m.div_ceil(TM) > max_groups {
            return Err(GpuError::Invalid { op: "matmul", detail: format!("{m} rows exceed one dispatch") });
        }
        rec.dispatch(&SHADER, &key, &p, &binds, [div_ceil(n, COLS_PER_GROUP), div_ceil(m, TM), 1])
    }

    /// The bindings (A, B, bias, C) and parameters of a region over `batch`
    /// products `strides` (A, B, C) elements apart, all row-major.
    #[allow(clippy::too_many_arguments)]
    fn region_params<'t>(
        &self,
        rec: &Recorder<'_>,
        a: &'t Tensor,
        b: &'t Tensor,
        bias: Option<&'t Tensor>,
        out: &'t Tensor,
        r: Region,
        batch: usize,
        strides: [usize; 3],
    ) -> ([Binding<'t>; 4], Params) {
        let (m, k, n) = (r.m, r.k, r.n);
        let span = |stride: usize, len: usize| (batch - 1) * stride + len;
        let (ab, a_off) = window(rec, a, r.a_start, span(strides[0], m * k));
        let (bb, b_off) = window(rec, b, r.b_start, span(strides[1], k * n));
        let (cb, c_off) = window(rec, out, r.c_start, span(strides[2], m * n));
        let (biasb, bias_off) = match bias {
            Some(t) => window(rec, t, r.bias_start, if r.bias_rows { m } else { n }),
            None => window(rec, b, 0, 1),
        };
        let p = Params {
            m: m as u32,
            n: n as u32,
            k: k as u32,
            alpha: self.alpha,
            lda: k as u32,
            ldb: n as u32,
            ldc: n as u32,
            a_batch: strides[0] as u32,
            b_batch: strides[1] as u32,
            c_batch: strides[2] as u32,
            a_off,
            b_off,
            c_off,
            bias_off,
            ..Params::zeroed()
        };
        ([ab, bb, biasb, cb], p)
    }
}

impl Matmul {
    /// As [`Matmul::record`], with `res` (laid out as `out`) added after the
    /// bias and before the activation: `out = act(alpha·op(A)·op(B) + bias +
    /// res)`, a layer's residual. Where the broadcast kernel runs the product
    /// the residual is part of its epilogue, one dispatch instead of two; the
    /// sums are the same either way.
    pub fn record_res(
        &self,
        rec: &mut Recorder<'_>,
        a: &Tensor,
        b: &Tensor,
        bias: Option<&Tensor>,
        res: &Tensor,
        out: &Tensor,
    ) -> Result<()> {
        let dims = self.check(a, b, bias, out)?;
        if res.numel() != out.numel() {
            return Err(shape_err("matmul", format!("residual {:?} should have the shape of the output {:?}", res.shape(), out.shape())));
        }
        let max = rec.gpu().max_binding() as usize / 4;
        let fits = [a, b, out, res].iter().all(|t| t.numel() + 64 <= max);
        if let Some((r, strides)) = self.whole_region(rec, fits, dims) {
            return self.record_batched(rec, a, b, bias, Some(res), out, r, dims.0, strides);
        }
        let sum = rec.gpu().empty(out.shape(), DType::F32)?;
        Matmul { act: Act::None, ..*self }.record(rec, a, b, bias, &sum)?;
        let res = res.reshape(out.shape()).expect("as many elements");
        super::elementwise::binary(rec, super::elementwise::Binary::Add, &sum, &res, out, self.act)
    }

    /// The region and strides `record_batched` takes for a whole product
    /// (`dims` from `check`), where the broadcast kernel runs it.
    fn whole_region(
        &self,
        rec: &Recorder<'_>,
        fits: bool,
        (_, m, k, n, b_batched): (usize, usize, usize, usize, bool),
    ) -> Option<(Region, [usize; 3])> {
        (fits && !self.trans_a && !self.trans_b && k % 4 == 0 && n % 4 == 0 && bcast_supported(rec.gpu())).then(|| {
            let r = Region { a_start: 0, b_start: 0, c_start: 0, m, k, n, bias_rows: false, bias_start: 0 };
            (r, [m * k, if b_batched { k * n } else { 0 }, m * n])
        })
    }

    /// `C = act(alpha·A·B + bias + res)` on `matmul_bcast.wgsl` over `batch`
    /// products `strides` (A, B, C) elements apart, A shared when its stride
    /// is 0, on CPU drivers: the untransposed products of `record` and
    /// `record_region`, and a 1×1 convolution of a batch of images (A its
    /// weights, B an image's [cin, h·w], bias by row, res laid out as C).
    /// k, n and the starts must be multiples of 4, and each operand fit one
    /// binding.
    #[allow(clippy::too_many_arguments)]
    pub(crate) fn record_batched(
        &self,
        rec: &mut Recorder<'_>,
        a: &Tensor,
        b: &Tensor,
        bias: Option<&Tensor>,
        res: Option<&Tensor>,
        out: &Tensor,
        r: Region,
        batch: usize,
        strides: [usize; 3],
    ) -> Result<()> {
        let (m, k, n) = (r.m, r.k, r.n);
        let span = |s: usize, len: usize| (batch.max(1) - 1) * s + len;
        let blen = if r.bias_rows { m } else { n };
        if self.trans_a || self.trans_b || m * k * n * batch == 0 {
            return Err(GpuError::Invalid { op: "matmul", detail: "batched regions are untransposed and non-empty".into() });
        }
        if r.a_start + span(strides[0], m * k) > a.numel()
            || r.b_start + span(strides[1], k * n) > b.numel()
            || r.c_start + span(strides[2], m * n) > out.numel()
            || res.is_some_and(|t| r.c_start + span(strides[2], m * n) > t.numel())
            || bias.is_some_and(|t| r.bias_start + blen > t.numel())
        {
            return Err(shape_err("matmul", format!("region {r:?} over {batch} batches reaches past its tensors")));
        }
        let vec4s = [k, n, r.a_start, r.b_start, r.c_start, strides[0], strides[1], strides[2]];
        if !bcast_supported(rec.gpu()) || vec4s.iter().any(|v| v % 4 != 0) {
            return Err(GpuError::Invalid {
                op: "matmul",
                detail: format!("batched region {r:?}: not whole vec4s, or no broadcast kernel"),
            });
        }
        let long = k >= LONG_K && batch.max(1) * m * k * n >= LONG_MACS;
        let tile = BcastTile::new(m, n, long);
        let key = KernelKey::new(&BCAST_SHADER, "main").with("RL", tile.rl as u32).with("LONG", long as u32).with("WIDE", tile.wide as u32);
        let ([_, _, biasb, cb], mut p) = self.region_params(rec, a, b, bias, out, r, batch, strides);
        // A and B as texels: constants (weights) bound in place.
        let (ab, a_off) = texel_window(rec, a, r.a_start, span(strides[0], m * k));
        let (bb, b_off) = texel_window(rec, b, r.b_start, span(strides[1], k * n));
        (p.a_off, p.b_off) = (a_off, b_off);
        // No residual: the bias's binding (one texel of it) stands in.
        let resb = match res {
            Some(t) => {
                let (rb, off) = window(rec, t, r.c_start, (batch.max(1) - 1) * strides[2] + r.m * r.n);
                p.res_off = off;
                rb
            }
            None => biasb,
        };
        let binds = [ab, bb, biasb, cb, resb.texels()];
        // Where B (k×n) is the larger operand, blocks of rows run fastest:
        // B's block of columns is then read from cache by each, and A, the
        // smaller, is re-read instead.
        let rows_fastest = n > m;
        p.flags = epilogue_flags(bias.is_some(), res.is_some(), r.bias_rows, self.act) | if rows_fastest { ROWS_FASTEST } else { 0 };
        if [p.a_off, p.b_off, p.c_off, p.res_off].iter().any(|o| o % 4 != 0) {
            return Err(GpuError::Invalid { op: "matmul", detail: "operand windows not at whole vec4s".into() });
        }
        let (cols, rows) = (div_ceil(n, tile.cols()), div_ceil(m, 8 * tile.rl));
        let groups = if rows_fastest { [rows, cols, batch as u32] } else { [cols, rows, batch as u32] };
        let max_groups = rec.gpu().limits().max_compute_workgroups_per_dimension;
        if groups.iter().any(|&g| g > max_groups) {
            return Err(GpuError::Invalid { op: "matmul", detail: format!("{m}×{n} over {batch} batches exceeds one dispatch") });
        }
        rec.dispatch(&BCAST_SHADER, &key, &p, &binds, groups)
    }
}

/// `batch` row-major `rows × cols` matrices, transposed into a new tensor.
fn transposed(rec: &mut Recorder<'_>, t: &Tensor, batch: usize, rows: usize, cols: usize) -> Result<Tensor> {
    let out = rec.gpu().empty(&[batch, cols, rows], DType::F32)?;
    let src = Strided { offset: 0, strides: vec![rows * cols, 1, cols] };
    copy_strided(rec, t, &src, &out, &Strided::contiguous(&[batch, cols, rows]), &[batch, cols, rows])?;
    Ok(out)
}

/// Whether the adapter takes the wide kernel's 64 KiB uniform windows at
/// 256-byte offsets (every WebGPU adapter but downlevel ones).
fn wide_supported(rec: &Recorder<'_>) -> bool {
    let l = rec.gpu().limits();
    l.max_uniform_buffer_binding_size >= WINDOW_BYTES && l.min_uniform_buffer_offset_alignment <= 256
}

/// The blocked layout of a left operand (m×k) for the wide kernel: blocks of
/// 16 rows by chunks of `kc` columns, each one uniform window (see
/// `pack_blocks` in the shader).
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct Blocks {
    pub m: usize,
    pub k: usize,
    pub kc: usize,
    pub chunks: usize,
}

impl Blocks {
    pub fn new(m: usize, k: usize) -> Blocks {
        let chunks = k.div_ceil(MAX_KC).max(1);
        // Equal chunks, a multiple of 4 so every window starts 256-byte aligned.
        let kc = k.div_ceil(chunks).div_ceil(4) * 4;
        Blocks { m, k, kc, chunks }
    }
    fn blocks(&self) -> usize {
        self.m.div_ceil(WIDE_ROWS)
    }
    /// Byte offset of the window of block `i`, chunk `j`.
    fn window(&self, i: usize, j: usize) -> u64 {
        ((i * self.chunks + j) * WIDE_ROWS * self.kc * 4) as u64
    }
    /// Floats of the packed tensor, including the tail that lets the last
    /// window bind a full 64 KiB.
    pub fn floats(&self) -> usize {
        self.blocks() * self.chunks * WIDE_ROWS * self.kc + (WINDOW_BYTES as usize / 4 - WIDE_ROWS * self.kc)
    }
    /// Host packing of a row-major m×k matrix, for constant left operands.
    pub fn pack(&self, a: &[f32]) -> Vec<f32> {
        let mut out = vec![0f32; self.floats()];
        for r in 0..self.m {
            let (i, q, lane) = (r / WIDE_ROWS, (r % WIDE_ROWS) / 4, r % 4);
            for c in 0..self.k {
                let (j, kk) = (c / self.kc, c % self.kc);
                let base = (i * self.chunks + j) * WIDE_ROWS * self.kc;
                out[base + (q * self.kc + kk) * 4 + lane] = a[r * self.k + c];
            }
        }
        out
    }
}

/// A constant left operand (weights) packed once on the host for the wide
/// kernel.
pub struct PackedRows {
    pub tensor: Tensor,
    pub blocks: Blocks,
}

impl PackedRows {
    pub fn upload(gpu: &crate::gpu::Gpu, m: usize, k: usize, a: &[f32]) -> Result<PackedRows> {
        if a.len() != m * k || m == 0 || k == 0 {
            return Err(shape_err("matmul", format!("{} values for a {m}×{k} matrix", a.len())));
        }
        let blocks = Blocks::new(m, k);
        let packed = blocks.pack(a);
        Ok(PackedRows { tensor: gpu.upload(&[packed.len()], &packed)?, blocks })
    }
}

/// The left operand of one wide product, as its windows are bound.
#[derive(Clone, Copy)]
enum LeftOperand<'t> {
    /// In the blocked layout.
    Blocks { tensor: &'t Tensor, blocks: Blocks },
    /// Row-major m×k with k ≤ `MAX_KC` and a multiple of 4 (so every block
    /// starts 256-byte aligned and the shader needs no k tail), in a buffer
    /// of at least one window. A partial last block's rows past m read
    /// whatever follows (bounds-checked) and are never stored.
    Rows { tensor: &'t Tensor, m: usize, k: usize },
}

impl LeftOperand<'_> {
    fn blocks(&self) -> Blocks {
        match *self {
            LeftOperand::Blocks { blocks, .. } => blocks,
            LeftOperand::Rows { m, k, .. } => Blocks { m, k, kc: k, chunks: 1 },
        }
    }

    /// The window of block `i`, chunk `j`, and the vec4 where the block starts
    /// inside it. A row window that would run past the buffer's end is moved
    /// back to end there.
    fn window(&self, i: usize, j: usize) -> (Binding<'_>, u32) {
        match *self {
            LeftOperand::Blocks { tensor, blocks } => (Binding::Uniform { tensor, offset: blocks.window(i, j), size: WINDOW_BYTES }, 0),
            LeftOperand::Rows { tensor, k, .. } => {
                let start = (i * WIDE_ROWS * k * 4) as u64;
                let last = (tensor.buffer().size() - WINDOW_BYTES) / 256 * 256;
                let offset = start.min(last);
                (Binding::Uniform { tensor, offset, size: WINDOW_BYTES }, ((start - offset) / 16) as u32)
            }
        }
    }
}

/// The right operand, bias and output of one wide product.
struct Wide<'t> {
    b: &'t Tensor,
    b_start: usize,
    ldb: usize,
    b_vec4: bool,
    bias: Option<&'t Tensor>,
    bias_rows: bool,
    bias_start: usize,
    out: &'t Tensor,
    c_start: usize,
    n: usize,
}

impl Matmul {
    /// Records `out = act(alpha·A·B + bias)` for a packed A (m×k) and
    /// row-major B [k, n]; `out` is [m, n].
    pub fn record_packed(&self, rec: &mut Recorder<'_>, a: &PackedRows, b: &Tensor, bias: Option<&Tensor>, out: &Tensor) -> Result<()> {
        let (m, k) = (a.blocks.m, a.blocks.k);
        let n = b.numel() / k.max(1);
        if self.trans_a || self.trans_b || b.numel() != k * n || out.numel() != m * n || bias.is_some_and(|t| t.numel() != n) {
            return Err(shape_err("matmul", format!("packed {m}×{k} times {:?} into {:?}", b.shape(), out.shape())));
        }
        if !wide_supported(rec) {
            return Err(GpuError::Invalid {
                op: "matmul",
                detail: "packed operands need 64 KiB uniform bindings, which this adapter lacks".into(),
            });
        }
        self.record_wide(
            rec,
            LeftOperand::Blocks { tensor: &a.tensor, blocks: a.blocks },
            Wide { b, b_start: 0, ldb: n, b_vec4: n.is_multiple_of(4), bias, bias_rows: false, bias_start: 0, out, c_start: 0, n },
        )
    }

    /// Packs op(A) of `record` into `packed` on the device.
    fn record_pack(&self, rec: &mut Recorder<'_>, a: &Tensor, bl: &Blocks, packed: &Tensor) -> Result<()> {
        let key = KernelKey::new(&SHADER, "pack_blocks").with("TRANS_A", self.trans_a as u32);
        let p = Params {
            m: bl.m as u32,
            k: bl.k as u32,
            lda: if self.trans_a { bl.m } else { bl.k } as u32,
            kc: bl.kc as u32,
            chunks: bl.chunks as u32,
            ..Params::zeroed()
        };
        let vec4s = bl.blocks() * bl.chunks * WIDE_ROWS / 4 * bl.kc;
        let groups = super::grid_1d(rec, vec4s)?;
        rec.dispatch_at(&SHADER, &key, &p, &[(1, a.into()), (4, packed.into())], groups)
    }

    /// One dispatch per (block of 16 rows, K chunk): each binds its window of
    /// the packed A and covers every column; later chunks continue from the
    /// partial sums in C, so the summation order is that of one pass over k.
    fn record_wide(&self, rec: &mut Recorder<'_>, a: LeftOperand<'_>, w: Wide<'_>) -> Result<()> {
        let bl = a.blocks();
        let (m, k, n) = (bl.m, bl.k, w.n);
        let a_rows = matches!(a, LeftOperand::Rows { .. });
        let max_groups = rec.gpu().limits().max_compute_workgroups_per_dimension as usize;
        if n.div_ceil(WIDE_COLS_PER_GROUP) > max_groups {
            return Err(GpuError::Invalid { op: "matmul", detail: format!("{n} columns exceed one dispatch") });
        }
        let key = KernelKey::new(&SHADER, "wide")
            .with("TRANS_B", self.trans_b as u32)
            .with("HAS_BIAS", w.bias.is_some() as u32)
            .with("BIAS_ROWS", w.bias_rows as u32)
            .with("ACT", self.act.code())
            .with("B_VEC4", w.b_vec4 as u32)
            .with("A_ROWS", a_rows as u32);
        let b_len = if self.trans_b { n * w.ldb } else { k * w.ldb };
        let (bb, b_off) = window(rec, w.b, w.b_start, b_len);
        let (cb, c_off) = window(rec, w.out, w.c_start, m * n);
        let blen = if w.bias_rows { m } else { n };
        let (biasb, bias_off) = match w.bias {
            Some(t) => window(rec, t, w.bias_start, blen),
            None => window(rec, w.b, 0, 1),
        };
        let groups = [div_ceil(n, WIDE_COLS_PER_GROUP), 1, 1];
        for i in 0..bl.blocks() {
            let rows = WIDE_ROWS.min(m - i * WIDE_ROWS);
            for j in 0..bl.chunks {
                let k0 = j * bl.kc;
                let klen = bl.kc.min(k - k0);
                let (aw, a_off) = a.window(i, j);
                let flags = if j > 0 { CONTINUE } else { 0 } | if j + 1 == bl.chunks { LAST } else { 0 };
                // Column k0 of op(B): row k0 of B, or element k0 of each row when transposed.
                let b_k0 = if self.trans_b { k0 } else { k0 * w.ldb };
                let p = Params {
                    m: rows as u32,
                    n: n as u32,
                    k: klen as u32,
                    alpha: self.alpha,
                    lda: if a_rows { k / 4 } else { 0 } as u32,
                    a_off,
                    ldb: w.ldb as u32,
                    ldc: n as u32,
                    b_off: b_off + b_k0 as u32,
                    c_off: c_off + (i * WIDE_ROWS * n) as u32,
                    bias_off: bias_off + if w.bias_rows { (i * WIDE_ROWS) as u32 } else { 0 },
                    kc: bl.kc as u32,
                    chunks: bl.chunks as u32,
                    flags,
                    ..Params::zeroed()
                };
                rec.dispatch_at(&SHADER, &key, &p, &[(2, bb), (3, biasb), (4, cb), (5, aw)], groups)?;
            }
        }
        Ok(())
    }
}

/// CPU reference in the shader's summation order (k ascending, fused
/// multiply-add), so results agree to rounding. `a`, `b` are row-major with the
/// same layout conventions as [`Matmul::record`].
#[allow(clippy::too_many_arguments)]
pub fn matmul_ref(
    spec: &Matmul,
    a: &[f32],
    b: &[f32],
    bias: Option<&[f32]>,
    batch: usize,
    m: usize,
    k: usize,
    n: usize,
    b_batched: bool,
) -> Vec<f32> {
    use ndarray::{s, Array3, ArrayView3};
    let a3 = if spec.trans_a {
        ArrayView3::from_shape((batch, k, m), a).unwrap().permuted_axes([0, 2, 1]).to_owned()
    } else {
        ArrayView3::from_shape((batch, m, k), a).unwrap().to_owned()
    };
    let bn = if b_batched { batch } else { 1 };
    let b3 = if spec.trans_b {
        ArrayView3::from_shape((bn, n, k), b).unwrap().permuted_axes([0, 2, 1]).to_owned()
    } else {
        ArrayView3::from_shape((bn, k, n), b).unwrap().to_owned()
    };
    let mut c = Array3::<f32>::zeros((batch, m, n));
    for bi in 0..batch {
        let bm = b3.slice(s![if b_batched { bi } else { 0 }, .., ..]);
        for i in 0..m {
            for j in 0..n {
                let mut acc = 0f32;
                for kk in 0..k {
                    acc = a3[[bi, i, kk]].mul_add(bm[[kk, j]], acc);
                }
                let v = spec.alpha * acc + bias.map(|bv| bv[j]).unwrap_or(0.0);
                c[[bi, i, j]] = spec.act.apply(v);
            }
        }
    }
    c.into_raw_vec_and_offset().0
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::gpu::Gpu;
    use crate::ops::testutil::{assert_close, gpu, rand_vec, tunings};

    #[allow(clippy::too_many_arguments)]
    fn run(spec: Matmul, batch: usize, m: usize, k: usize, n: usize, b_batched: bool, bias: bool, seed: u64) {
        for g in tunings() {
            run_on(g, spec, batch, m, k, n, b_batched, bias, seed);
        }
    }

    #[allow(clippy::too_many_arguments)]
    fn run_on(g: &Gpu, spec: Matmul, batch: usize, m: usize, k: usize, n: usize, b_batched: bool, bias: bool, seed: u64) {
        let a = rand_vec(batch * m * k, seed);
        let bn = if b_batched { batch } else { 1 };
        let b = rand_vec(bn * k * n, seed + 1);
        let bv = rand_vec(n, seed + 2);
        let a_shape = if spec.trans_a { [batch, k, m] } else { [batch, m, k] };
        let b_shape = if spec.trans_b { [bn, n, k] } else { [bn, k, n] };
        let ta = g.upload(&a_shape, &a).unwrap();
        let tb = g.upload(&b_shape, &b).unwrap();
        let tbias = g.upload(&[n], &bv).unwrap();
        let out = g.empty(&[batch, m, n], crate::gpu::DType::F32).unwrap();
        let mut rec = g.recorder();
        spec.record(&mut rec, &ta, &tb, bias.then_some(&tbias), &out).unwrap();
        drop(rec.submit().unwrap());
        let got = g.read(&out).unwrap();
        let want = matmul_ref(&spec, &a, &b, bias.then_some(&bv), batch, m, k, n, b_batched);
        // Same summation order as the reference: 1e-5.
        assert_close(&format!("matmul {spec:?} {batch}x{m}x{k}x{n} ({:?} tuning)", g.tuning()), &got, &want, 1e-5);
    }

    #[test]
    fn plain_shapes_that_do_not_divide_tiles() {
        run(Matmul::new(), 1, 37, 19, 261, false, false, 1);
        run(Matmul::new(), 1, 1, 1, 1, false, false, 2);
        run(Matmul::new(), 1, 9, 130, 5, false, true, 3);
    }

    #[test]
    fn transposes_bias_activation_batches() {
        for (ta, tb) in [(false, true), (true, false), (true, true)] {
            run(Matmul::new().trans_a(ta).trans_b(tb), 3, 17, 33, 45, true, false, 10);
        }
        run(Matmul::new().trans_b(true).act(Act::Gelu), 2, 21, 16, 30, false, true, 11);
        run(Matmul::new().alpha(0.125).act(Act::Relu), 4, 13, 7, 64, true, true, 12);
    }

    #[test]
    fn packed_left_operand() {
        let Some(g) = gpu() else { return };
        for (m, k, n) in [(37usize, 19usize, 261usize), (8, 64, 512), (5, 3, 7), (20, 1500, 132)] {
            let a = rand_vec(m * k, 20);
            let b = rand_vec(k * n, 21);
            let bv = rand_vec(n, 22);
            let pa = PackedRows::upload(g, m, k, &a).unwrap();
            let tb = g.upload(&[k, n], &b).unwrap();
            let tbias = g.upload(&[n], &bv).unwrap();
            let out = g.empty(&[m, n], crate::gpu::DType::F32).unwrap();
            let spec = Matmul::new().act(Act::Relu);
            let mut rec = g.recorder();
            spec.record_packed(&mut rec, &pa, &tb, Some(&tbias), &out).unwrap();
            rec.submit().unwrap();
            let want = matmul_ref(&spec, &a, &b, Some(&bv), 1, m, k, n, false);
            assert_close(&format!("packed {m}x{k}x{n}"), &g.read(&out).unwrap(), &want, 1e-5);
        }
    }

    #[test]
    fn constant_operands_are_bound_as_their_own_texels() {
        // Weights uploaded as constants keep texels of their own, which the
        // broadcast kernel binds instead of copying them in every pass; a
        // region of one counts its offset from the constant's first element.
        let Some(g) = gpu() else { return };
        let (m, k, n) = (40usize, 64usize, 36usize);
        let a = rand_vec(2 * m * k, 70);
        let b = rand_vec(k * n, 71);
        let ta = g.upload_constant(&[2, m, k], &a).unwrap();
        let tb = g.upload_constant(&[k, n], &b).unwrap();
        let out = g.empty(&[m, n], crate::gpu::DType::F32).unwrap();
        let spec = Matmul::new();
        let product = |ta: &Tensor| {
            let mut rec = g.recorder();
            let r = Region { a_start: m * k, b_start: 0, c_start: 0, m, k, n, bias_rows: false, bias_start: 0 };
            spec.record_region(&mut rec, ta, &tb, None, &out, r).unwrap();
            let copied = rec.texel_bytes_copied();
            rec.submit().unwrap();
            (g.read(&out).unwrap(), copied)
        };
        let (got, copied) = product(&ta);
        assert_close("second matrix of a constant", &got, &matmul_ref(&spec, &a[m * k..], &b, None, 1, m, k, n, false), 1e-5);
        if bcast_supported(g) {
            assert_eq!(copied, 0, "constant operands were copied into scratch texels");
        }
        // Writing a constant rewrites its texels too.
        let a2 = rand_vec(2 * m * k, 72);
        g.write(&ta, bytemuck::cast_slice(&a2)).unwrap();
        let (got, _) = product(&ta);
        assert_close("rewritten constant", &got, &matmul_ref(&spec, &a2[m * k..], &b, None, 1, m, k, n, false), 1e-5);
        // An operand that is not a constant is copied (A's second matrix).
        let (got, copied) = product(&g.upload(&[2, m, k], &a).unwrap());
        assert_close("plain operand", &got, &matmul_ref(&spec, &a[m * k..], &b, None, 1, m, k, n, false), 1e-5);
        if bcast_supported(g) {
            assert!(copied >= (m * k * 4) as u64, "{copied} bytes copied for a {m}×{k} operand");
        }
    }

    #[test]
    fn texels_only_constants_multiply_read_back_and_rewrite() {
        // Packed weights kept as texels alone: the product reads them, a
        // read copies the texels out, a write replaces them, and a buffer
        // binding is refused. 4 098×8 fills two rows of texels and four of a
        // third; 3·4 096·4 + 6 values end on half a texel.
        let Some(g) = gpu() else { return };
        let odd = rand_vec(3 * 4096 * 4 + 6, 83);
        assert_eq!(g.read(&g.upload_texels(&[odd.len()], &odd).unwrap()).unwrap(), odd, "a partial last texel read back");
        let (m, k, n) = (4098usize, 8usize, 12usize);
        let a = rand_vec(m * k, 80);
        let b = rand_vec(k * n, 81);
        let ta = g.upload_texels(&[m, k], &a[..]).unwrap();
        let tb = g.upload(&[k, n], &b).unwrap();
        assert_eq!(g.read(&ta).unwrap(), a, "texels read back");
        let out = g.empty(&[m, n], crate::gpu::DType::F32).unwrap();
        let product = || {
            let mut rec = g.recorder();
            Matmul::new().record(&mut rec, &ta, &tb, None, &out).unwrap();
            rec.submit().unwrap();
            g.read(&out).unwrap()
        };
        assert_close("texels-only left operand", &product(), &matmul_ref(&Matmul::new(), &a, &b, None, 1, m, k, n, false), 1e-5);
        let a2 = rand_vec(m * k, 82);
        g.write(&ta, bytemuck::cast_slice(&a2)).unwrap();
        assert_eq!(g.read(&ta).unwrap(), a2, "rewritten texels read back");
        assert_close("rewritten", &product(), &matmul_ref(&Matmul::new(), &a2, &b, None, 1, m, k, n, false), 1e-5);
        if bcast_supported(g) {
            // As a buffer (a transposed product copies A first): refused.
            let mut rec = g.recorder();
            let r = Matmul::new().trans_a(true).record(&mut rec, &ta.reshape(&[k, m]).unwrap(), &tb, None, &out);
            let e = r.expect_err("a texels-only tensor bound as a buffer").to_string();
            assert!(e.contains("only as texels"), "{e}");
        }
    }

    #[test]
    fn broadcast_kernel_row_groups_batches_and_edges() {
        // k and n multiples of 4 take matmul_bcast on CPU drivers: one, two
        // and four groups of 8 rows, batched and shared B, partial tiles; rows
        // or (n ≤ m) columns fastest.
        run(Matmul::new().alpha(0.5).act(Act::Relu), 3, 5, 12, 36, true, true, 50);
        run(Matmul::new(), 2, 13, 8, 100, false, true, 51);
        run(Matmul::new().act(Act::Gelu), 1, 70, 1024, 4, false, true, 52);
        run(Matmul::new().alpha(2.0), 4, 33, 64, 132, true, false, 53);
        // Transposed operands, transposed by a copy first (Q·Kᵀ of attention).
        run(Matmul::new().trans_b(true).alpha(0.25), 3, 50, 16, 52, true, false, 54);
        run(Matmul::new().trans_a(true).trans_b(true).act(Act::Sigmoid), 2, 9, 12, 8, false, true, 55);
        run(Matmul::new().trans_a(true), 1, 17, 20, 4, false, false, 56);
        // Operands over several rows of texels, the second batch's B starting
        // inside a row.
        run(Matmul::new(), 2, 9, 64, 1100, true, true, 57);
    }

    #[test]
    fn broadcast_kernel_odd_step_reads_nothing_past_k() {
        // Long sums of large products take two steps of four k per pass
        // (LONG_K, LONG_MACS): k = 1028 over 2×45×5804 ends on a half pass
        // whose loads run past the operands (k = 12 takes one step per pass).
        // Batches padded with NaN put NaN exactly there (B's rows k..k+3, the
        // texel after A's last row), so a product of either with the other's
        // zeroed half shows.
        let Some(g) = gpu() else { return };
        if !bcast_supported(g) {
            return;
        }
        for (k, n) in [(12usize, 20usize), (1028, 5804)] {
            let (batch, m) = (2usize, 45usize);
            assert_eq!(k >= LONG_K && batch * m * k * n >= LONG_MACS, k == 1028);
            let strides = [m * k + 4, (k + 4) * n, m * n];
            let (a, b) = (rand_vec(batch * m * k, 70), rand_vec(batch * k * n, 71));
            let mut pa = vec![f32::NAN; batch * strides[0]];
            let mut pb = vec![f32::NAN; batch * strides[1]];
            for i in 0..batch {
                pa[i * strides[0]..][..m * k].copy_from_slice(&a[i * m * k..][..m * k]);
                pb[i * strides[1]..][..k * n].copy_from_slice(&b[i * k * n..][..k * n]);
            }
            let (ta, tb) = (g.upload(&[pa.len()], &pa).unwrap(), g.upload(&[pb.len()], &pb).unwrap());
            let out = g.empty(&[batch * m * n], crate::gpu::DType::F32).unwrap();
            let r = Region { a_start: 0, b_start: 0, c_start: 0, m, k, n, bias_rows: false, bias_start: 0 };
            let mut rec = g.recorder();
            Matmul::new().record_batched(&mut rec, &ta, &tb, None, None, &out, r, batch, strides).unwrap();
            rec.submit().unwrap();
            let want = matmul_ref(&Matmul::new(), &a, &b, None, batch, m, k, n, true);
            assert_close(&format!("k = {k}, NaN past k"), &g.read(&out).unwrap(), &want, 1e-5);
        }
    }

    #[test]
    fn residual_joins_the_epilogue_or_follows_the_product() {
        // act(alpha·A·B + bias + res): in the broadcast kernel's epilogue
        // (k and n whole vec4s, batched), else the product and then an add
        // (B transposed, k odd), on both tunings.
        for g in tunings() {
            for (batch, m, k, n, trans_b) in [(2usize, 37usize, 16usize, 100usize, false), (1, 20, 12, 36, true), (1, 9, 7, 20, false)] {
                let (a, b) = (rand_vec(batch * m * k, 80), rand_vec(k * n, 81));
                let (bv, res) = (rand_vec(n, 82), rand_vec(batch * m * n, 83));
                let ta = g.upload(&[batch, m, k], &a).unwrap();
                let tb = g.upload(&if trans_b { [n, k] } else { [k, n] }, &b).unwrap();
                let tbias = g.upload(&[n], &bv).unwrap();
                let tres = g.upload(&[batch * m * n], &res).unwrap();
                let out = g.empty(&[batch, m, n], crate::gpu::DType::F32).unwrap();
                let spec = Matmul::new().trans_b(trans_b).alpha(0.5).act(Act::Relu);
                let mut rec = g.recorder();
                spec.record_res(&mut rec, &ta, &tb, Some(&tbias), &tres, &out).unwrap();
                rec.submit().unwrap();
                let plain = matmul_ref(&Matmul::new().trans_b(trans_b).alpha(0.5), &a, &b, Some(&bv), batch, m, k, n, false);
                let want: Vec<f32> = plain.iter().zip(&res).map(|(v, r)| Act::Relu.apply(v + r)).collect();
                let what = format!("{:?}: {batch}×{m}×{k}×{n}, trans_b {trans_b}", g.tuning());
                assert_close(&what, &g.read(&out).unwrap(), &want, 1e-5);
            }
            // A residual of another size is refused.
            let t = g.upload(&[4, 4], &[0.0; 16]).unwrap();
            let mut rec = g.recorder();
            let e = Matmul::new().record_res(&mut rec, &t, &t, None, &g.upload(&[15], &[0.0; 15]).unwrap(), &t).unwrap_err();
            assert!(e.to_string().contains("residual"), "{e}");
        }
    }

    #[test]
    fn long_products_take_64_row_tiles_with_the_whole_epilogue() {
        // Long sums of large products take 64 rows (RL = 8), the last tile
        // partial, with the odd last step: by 64 columns (two texels of B a
        // lane, the last workgroup's second texels partly past n), and by 32
        // where n = 96 would leave 32 of 128 columns unused. A bias by row, a
        // residual, alpha and an activation on top.
        let Some(g) = gpu() else { return };
        if !bcast_supported(g) {
            return;
        }
        // Tiles that would mostly waste their rows or columns stay smaller.
        let tile = |rl, wide| BcastTile { rl, wide };
        assert_eq!(BcastTile::new(96, 1024, true), tile(4, true));
        assert_eq!(BcastTile::new(1024, 1024, false), tile(4, false));
        assert_eq!(BcastTile::new(16, 4096, true), tile(2, true));
        for ((m, k, n), expect) in [((250usize, 1028usize, 2100usize), tile(8, true)), ((5504, 1024, 96), tile(8, false))] {
            assert!(k >= LONG_K && m * k * n >= LONG_MACS);
            assert_eq!(BcastTile::new(m, n, true), expect);
            let (a, b) = (rand_vec(m * k, 72), rand_vec(k * n, 73));
            let (bv, res) = (rand_vec(m, 74), rand_vec(m * n, 75));
            let ta = g.upload(&[m, k], &a).unwrap();
            let tb = g.upload(&[k, n], &b).unwrap();
            let tbias = g.upload(&[m], &bv).unwrap();
            let tres = g.upload(&[m, n], &res).unwrap();
            let out = g.empty(&[m, n], crate::gpu::DType::F32).unwrap();
            let r = Region { a_start: 0, b_start: 0, c_start: 0, m, k, n, bias_rows: true, bias_start: 0 };
            let spec = Matmul::new().alpha(0.5).act(Act::Relu);
            let mut rec = g.recorder();
            spec.record_batched(&mut rec, &ta, &tb, Some(&tbias), Some(&tres), &out, r, 1, [0, 0, 0]).unwrap();
            rec.submit().unwrap();
            let plain = matmul_ref(&Matmul::new().alpha(0.5), &a, &b, None, 1, m, k, n, false);
            let want: Vec<f32> = plain.iter().enumerate().map(|(i, v)| Act::Relu.apply(v + bv[i / n] + res[i])).collect();
            assert_close(&format!("{m}×{k}×{n}, {expect:?}"), &g.read(&out).unwrap(), &want, 1e-5);
        }
    }

    #[test]
    fn broadcast_kernel_reads_texels_as_the_recorder_lays_them_out() {
        // Texel i at (i % TEXEL_ROW, i / TEXEL_ROW): the shader masks and shifts.
        let row = crate::gpu::TEXEL_ROW;
        assert!(row.is_power_of_two());
        let lookup = format!("vec2<u32>(i & {}u, i >> {}u)", row - 1, row.trailing_zeros());
        assert_eq!(BCAST_SHADER.wgsl().matches(&lookup).count(), 3, "a_at, b_at and res_at use {lookup}");
        let conv = super::super::conv::BCAST_SHADER.wgsl();
        assert_eq!(conv.matches(&lookup).count(), 1, "conv_bcast's w_at uses {lookup}");
        // The input's texels, at a signed index (padding before the first row).
        let signed = format!("vec2<i32>(i & {}, i >> {}u)", row - 1, row.trailing_zeros());
        assert_eq!(conv.matches(&signed).count(), 1, "conv_bcast's x_texel uses {signed}");
    }

    #[test]
    fn row_bias_and_every_activation_in_regions() {
        // The broadcast kernel's epilogue is chosen at run time: each
        // activation, and a bias by row (convolutions as products), on a
        // region inside larger tensors, rows not a multiple of 8.
        let Some(g) = gpu() else { return };
        let (m, k, n) = (37usize, 16usize, 100usize);
        let a = rand_vec(4 + m * k, 60);
        let b = rand_vec(k * n, 61);
        let bv = rand_vec(3 + m, 62);
        let ta = g.upload(&[4 + m * k], &a).unwrap();
        let tb = g.upload(&[k, n], &b).unwrap();
        let tbias = g.upload(&[3 + m], &bv).unwrap();
        let out = g.empty(&[8 + m * n], crate::gpu::DType::F32).unwrap();
        let r = Region { a_start: 4, b_start: 0, c_start: 8, m, k, n, bias_rows: true, bias_start: 3 };
        let plain = matmul_ref(&Matmul::new().alpha(0.5), &a[4..], &b, None, 1, m, k, n, false);
        for act in [Act::None, Act::Relu, Act::Sigmoid, Act::Gelu] {
            let mut rec = g.recorder();
            Matmul::new().alpha(0.5).act(act).record_region(&mut rec, &ta, &tb, Some(&tbias), &out, r).unwrap();
            rec.submit().unwrap();
            let want: Vec<f32> = plain.iter().enumerate().map(|(i, v)| act.apply(v + bv[3 + i / n])).collect();
            assert_close(&format!("row bias, {act:?}"), &g.read(&out).unwrap()[8..], &want, 1e-5);
        }
    }

    #[test]
    fn wide_kernel_blocks_chunks_and_edges() {
        // 3 row blocks (the last partial), 2 K chunks, columns not a multiple
        // of 128 (nor of 4, which would take matmul_bcast on CPU drivers).
        run(Matmul::new().alpha(0.5).act(Act::Relu), 1, 37, 1100, 261, false, true, 30);
        // Transposed operands and a column count that is not a multiple of 4.
        run(Matmul::new().trans_a(true).trans_b(true), 1, 40, 70, 389, false, true, 31);
        run(Matmul::new().trans_b(true).act(Act::Gelu), 1, 16, 2100, 131, false, false, 32);
    }

    #[test]
    fn wide_kernel_reads_row_major_left_operands_in_place() {
        // k = 1024: one block per window; the last (partial) block's window
        // is moved back to end at the buffer's end (n odd: not matmul_bcast's).
        run(Matmul::new().act(Act::Gelu), 1, 37, 1024, 261, false, true, 33);
        // k = 512 with B transposed and more rows than blocks of 16 divide.
        run(Matmul::new().trans_b(true).alpha(2.0), 1, 70, 512, 300, false, true, 34);
    }

    #[test]
    fn device_packing_matches_host_packing() {
        let Some(g) = gpu() else { return };
        for (m, k) in [(37usize, 1100usize), (5, 3), (16, 1024)] {
            let a = rand_vec(m * k, 40);
            let bl = Blocks::new(m, k);
            assert!(bl.kc <= MAX_KC && bl.kc.is_multiple_of(4) && bl.kc * bl.chunks >= k, "{bl:?}");
            let want = bl.pack(&a);
            let ta = g.upload(&[m, k], &a).unwrap();
            let packed = g.empty(&[bl.floats()], crate::gpu::DType::F32).unwrap();
            let mut rec = g.recorder();
            rec.zero(&packed);
            Matmul::new().record_pack(&mut rec, &ta, &bl, &packed).unwrap();
            rec.submit().unwrap();
            assert_eq!(g.read(&packed).unwrap(), want, "{m}x{k}");
        }
    }

    #[test]
    fn mismatched_shapes_are_errors() {
        let Some(g) = gpu() else { return };
        let a = g.upload(&[4, 5], &[0.0; 20]).unwrap();
        let b = g.upload(&[6, 3], &[0.0; 18]).unwrap();
        let out = g.empty(&[4, 3], crate::gpu::DType::F32).unwrap();
        let mut rec = g.recorder();
        let e = Matmul::new().record(&mut rec, &a, &b, None, &out).unwrap_err();
        assert!(e.to_string().contains("inner dimensions differ"), "{e}");
    }
}
