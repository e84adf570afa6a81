//! Batched matrix multiply with optional transposes, bias and activation:
//! `shaders/matmul.wgsl`. Linear layers, attention scores (Q·Kᵀ) and
//! attention-weighted values (P·V) all go through here.

use bytemuck::{Pod, Zeroable};

use super::{div_ceil, shader, shape_err, window, Act};
use crate::gpu::{GpuError, KernelKey, Recorder, Result, ShaderSource, Tensor};

pub const SHADER: ShaderSource = shader!("matmul");

/// Rows per invocation and invocations per workgroup, as in the shader.
const TM: usize = 8;
const COLS_PER_GROUP: usize = 64 * 8;

#[repr(C)]
#[derive(Clone, Copy, Pod, Zeroable)]
struct Params {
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
}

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
            return Err(shape_err(op, format!("inner dimensions differ: A {:?} vs B {:?} (trans_a {}, trans_b {})", a.shape(), b.shape(), self.trans_a, self.trans_b)));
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
        let key = KernelKey::new(&SHADER, "main")
            .with("TRANS_A", self.trans_a as u32)
            .with("TRANS_B", self.trans_b as u32)
            .with("HAS_BIAS", bias.is_some() as u32)
            .with("ACT", self.act.code())
            .with("B_VEC4", (!self.trans_b && n % 4 == 0 && (b_batched as usize * k * n) % 4 == 0) as u32);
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
                return Err(GpuError::BindingTooLarge { op: "matmul", bytes: (a_mat.max(c_mat) * 4) as u64, limit: rec.gpu().max_binding() });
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
                };
                let groups = [div_ceil(n, COLS_PER_GROUP), div_ceil(nr, TM), nb as u32];
                rec.dispatch(&SHADER, &key, &p, &[ab, bbind, bias_bind, cb, ab], groups)?;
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
    pub fn record_region(&self, rec: &mut Recorder<'_>, a: &Tensor, b: &Tensor, bias: Option<&Tensor>, out: &Tensor, r: Region) -> Result<()> {
        let (m, k, n) = (r.m, r.k, r.n);
        if self.trans_a || self.trans_b || m * k == 0 || n == 0 {
            return Err(GpuError::Invalid { op: "matmul", detail: "regions are untransposed and non-empty".into() });
        }
        let blen = if r.bias_rows { m } else { n };
        if r.a_start + m * k > a.numel() || r.b_start + k * n > b.numel() || r.c_start + m * n > out.numel() || bias.is_some_and(|t| r.bias_start + blen > t.numel()) {
            return Err(shape_err("matmul", format!("region {r:?} reaches past its tensors")));
        }
        let b_vec4 = n % 4 == 0 && r.b_start % 4 == 0;
        let key = KernelKey::new(&SHADER, "main")
            .with("HAS_BIAS", bias.is_some() as u32)
            .with("BIAS_ROWS", r.bias_rows as u32)
            .with("ACT", self.act.code())
            .with("B_VEC4", b_vec4 as u32);
        let (ab, a_off) = window(rec, a, r.a_start, m * k);
        let (bb, b_off) = window(rec, b, r.b_start, k * n);
        let (cb, c_off) = window(rec, out, r.c_start, m * n);
        let (biasb, bias_off) = match bias {
            Some(t) => window(rec, t, r.bias_start, blen),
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
            a_batch: 0,
            b_batch: 0,
            c_batch: 0,
            a_off,
            b_off,
            c_off,
            bias_off,
        };
        let max_groups = rec.gpu().limits().max_compute_workgroups_per_dimension as usize;
        if m.div_ceil(TM) > max_groups {
            return Err(GpuError::Invalid { op: "matmul", detail: format!("{m} rows exceed one dispatch") });
        }
        rec.dispatch(&SHADER, &key, &p, &[ab, bb, biasb, cb, ab], [div_ceil(n, COLS_PER_GROUP), div_ceil(m, TM), 1])
    }
}

/// The left operand of a product in the packed layout: groups of four rows,
/// each column of a group one vec4 (rows padded with zeros to a multiple of
/// four). Constant left operands (weights) are packed once; the kernel then
/// fetches four rows per uniform load.
pub struct PackedRows {
    pub tensor: Tensor,
    pub m: usize,
    pub k: usize,
}

impl PackedRows {
    pub fn pack(m: usize, k: usize, a: &[f32]) -> Vec<f32> {
        let mut out = vec![0f32; m.div_ceil(4) * 4 * k];
        for r in 0..m {
            for c in 0..k {
                out[((r / 4) * k + c) * 4 + r % 4] = a[r * k + c];
            }
        }
        out
    }

    pub fn upload(gpu: &crate::gpu::Gpu, m: usize, k: usize, a: &[f32]) -> Result<PackedRows> {
        if a.len() != m * k || m == 0 || k == 0 {
            return Err(shape_err("matmul", format!("{} values for a {m}×{k} matrix", a.len())));
        }
        let packed = Self::pack(m, k, a);
        Ok(PackedRows { tensor: gpu.upload(&[packed.len()], &packed)?, m, k })
    }
}

impl Matmul {
    /// Records `out = act(alpha·A·B + bias)` for a packed A (m×k) and
    /// row-major B [k, n]; `out` is [m, n].
    pub fn record_packed(&self, rec: &mut Recorder<'_>, a: &PackedRows, b: &Tensor, bias: Option<&Tensor>, out: &Tensor) -> Result<()> {
        let (m, k) = (a.m, a.k);
        let n = b.numel() / k.max(1);
        if self.trans_a || self.trans_b || b.numel() != k * n || out.numel() != m * n || bias.is_some_and(|t| t.numel() != n) {
            return Err(shape_err("matmul", format!("packed {m}×{k} times {:?} into {:?}", b.shape(), out.shape())));
        }
        let key = KernelKey::new(&SHADER, "main")
            .with("A_PACKED", 1)
            .with("HAS_BIAS", bias.is_some() as u32)
            .with("ACT", self.act.code())
            .with("B_VEC4", (n % 4 == 0) as u32);
        let (ab, _) = window(rec, &a.tensor, 0, a.tensor.numel());
        let (bb, _) = window(rec, b, 0, b.numel());
        let (cb, _) = window(rec, out, 0, out.numel());
        let (biasb, _) = match bias {
            Some(t) => window(rec, t, 0, n),
            None => window(rec, b, 0, 1),
        };
        let p = Params { m: m as u32, n: n as u32, k: k as u32, alpha: self.alpha, lda: k as u32, ldb: n as u32, ldc: n as u32, a_batch: 0, b_batch: 0, c_batch: 0, a_off: 0, b_off: 0, c_off: 0, bias_off: 0 };
        rec.dispatch(&SHADER, &key, &p, &[ab, bb, biasb, cb, ab], [div_ceil(n, COLS_PER_GROUP), div_ceil(m, TM), 1])
    }
}

/// CPU reference in the shader's summation order (k ascending, fused
/// multiply-add), so results agree to rounding. `a`, `b` are row-major with the
/// same layout conventions as [`Matmul::record`].
#[allow(clippy::too_many_arguments)]
pub fn matmul_ref(spec: &Matmul, a: &[f32], b: &[f32], bias: Option<&[f32]>, batch: usize, m: usize, k: usize, n: usize, b_batched: bool) -> Vec<f32> {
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
    use crate::ops::testutil::{assert_close, gpu, rand_vec};

    fn run(spec: Matmul, batch: usize, m: usize, k: usize, n: usize, b_batched: bool, bias: bool, seed: u64) {
        let Some(g) = gpu() else { return };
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
        assert_close(&format!("matmul {spec:?} {batch}x{m}x{k}x{n}"), &got, &want, 1e-5);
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
        for (m, k, n) in [(37usize, 19usize, 261usize), (8, 64, 512), (5, 3, 7)] {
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
