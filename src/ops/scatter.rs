//! Pooling weighted point features into a grid: `shaders/scatter.wgsl`
//! (compare-exchange atomic add; segmented sums over precomputed intervals)
//! and `shaders/scatter_atomic_f32.wgsl` (native float atomic add).
//!
//! Point `p` has weight `w[p]`, reads column `p % s` of `feat [c, s]`, and
//! adds into cell `cell[p]` of `out [c, cells]`; a negative cell drops it.
//! Voxel pooling is this with `w` the height probabilities and `feat` the
//! context features.

use crate::gpu::gpu_params;

use super::{grid_1d, shape_err};
use crate::gpu::{DType, GpuError, KernelKey, Recorder, Result, ShaderSource, Tensor};

pub const SHADER: ShaderSource = super::shader!("scatter", Params);
pub const SHADER_ATOMIC_F32: ShaderSource = super::shader!("scatter_atomic_f32", Params);

gpu_params! {
pub(crate) struct Params {
    points: u32,
    c: u32,
    s: u32,
    cells: u32,
    intervals: u32,
    _p0: u32,
    _p1: u32,
    _p2: u32,
}
}

/// Which atomic add the scatter uses.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum AtomicMode {
    /// Native `atomic<f32>` where the adapter has it, else compare-exchange.
    Auto,
    Native,
    CompareExchange,
}

fn check(op: &'static str, feat: &Tensor, weight: &Tensor, out: &Tensor) -> Result<(usize, usize, usize, usize)> {
    let (c, s) = match feat.shape() {
        &[c, s] => (c, s),
        sh => return Err(shape_err(op, format!("features must be [c, s], got {sh:?}"))),
    };
    let cells = match out.shape() {
        &[oc, cells] if oc == c => cells,
        sh => return Err(shape_err(op, format!("output {sh:?} must be [{c}, cells]"))),
    };
    if s == 0 || c == 0 || weight.numel() == 0 {
        return Err(GpuError::Invalid { op, detail: "empty features or points".into() });
    }
    Ok((c, s, weight.numel(), cells))
}

/// Records `out[:, cell[p]] += w[p] · feat[:, p % s]` with atomics. `out` is
/// added into, not cleared: zero it first for a plain pooling.
pub fn scatter_add(rec: &mut Recorder<'_>, mode: AtomicMode, feat: &Tensor, weight: &Tensor, cell: &Tensor, out: &Tensor) -> Result<()> {
    let op = "scatter_add";
    let (c, s, points, cells) = check(op, feat, weight, out)?;
    if cell.numel() != points || cell.dtype() != DType::I32 {
        return Err(shape_err(op, format!("cell indices must be {points} i32 values, got {:?} {:?}", cell.dtype(), cell.shape())));
    }
    let native = match mode {
        AtomicMode::Auto => rec.gpu().has_float_atomics(),
        AtomicMode::Native if !rec.gpu().has_float_atomics() => {
            return Err(GpuError::MissingFeature { op, feature: "SHADER_FLOAT32_ATOMIC", adapter: rec.gpu().info().name.clone() });
        }
        AtomicMode::Native => true,
        AtomicMode::CompareExchange => false,
    };
    let p = Params { points: points as u32, c: c as u32, s: s as u32, cells: cells as u32, intervals: 0, _p0: 0, _p1: 0, _p2: 0 };
    let groups = grid_1d(rec, points)?;
    let bind = [feat.into(), weight.into(), cell.into(), out.into()];
    if native {
        rec.dispatch(&SHADER_ATOMIC_F32, &KernelKey::new(&SHADER_ATOMIC_F32, "main"), &p, &bind, groups)
    } else {
        rec.dispatch(&SHADER, &KernelKey::new(&SHADER, "scatter_cas"), &p, &bind, groups)
    }
}

/// Point order and intervals for [`segment_sum`]: the kept points sorted by
/// cell, each with the feature column it reads, and per occupied cell its
/// (first, count, cell). For a fixed camera these never change, so they are
/// built once on the CPU.
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct Intervals {
    /// (point, point % s): the column comes precomputed, since a CPU driver
    /// divides one lane at a time.
    pub order: Vec<[u32; 2]>,
    /// (first index into `order`, length, cell, 0)
    pub intervals: Vec<[u32; 4]>,
}

impl Intervals {
    /// `cells[p]` for every point, over features of `s` columns.
    pub fn from_cells(cells: &[i32], s: usize) -> Intervals {
        let mut kept: Vec<u32> = (0..cells.len() as u32).filter(|&p| cells[p as usize] >= 0).collect();
        // Stable: points within a cell keep ascending order, so sums are reproducible.
        kept.sort_by_key(|&p| cells[p as usize]);
        let mut intervals = Vec::new();
        let mut i = 0;
        while i < kept.len() {
            let c = cells[kept[i] as usize];
            let start = i;
            while i < kept.len() && cells[kept[i] as usize] == c {
                i += 1;
            }
            intervals.push([start as u32, (i - start) as u32, c as u32, 0]);
        }
        let order = kept.iter().map(|&p| [p, p % s.max(1) as u32]).collect();
        Intervals { order, intervals }
    }
}

/// Records `out = 0; out[:, cell] = Σ_{p in interval} w[p] · feat[:, p % s]`
/// with no atomics. `order` and `intervals` are [`Intervals`] uploaded as u32
/// tensors ([n, 2] and [k, 4]).
pub fn segment_sum(rec: &mut Recorder<'_>, feat: &Tensor, weight: &Tensor, order: &Tensor, intervals: &Tensor, out: &Tensor) -> Result<()> {
    let op = "segment_sum";
    let (c, s, points, cells) = check(op, feat, weight, out)?;
    let k = match intervals.shape() {
        &[k, 4] => k,
        sh => return Err(shape_err(op, format!("intervals must be [k, 4], got {sh:?}"))),
    };
    match order.shape() {
        &[n, 2] if n <= points => {}
        sh => return Err(shape_err(op, format!("order must be [n, 2] with n at most the {points} points, got {sh:?}"))),
    }
    rec.zero(out);
    if k == 0 {
        return Ok(());
    }
    let p = Params { points: points as u32, c: c as u32, s: s as u32, cells: cells as u32, intervals: k as u32, _p0: 0, _p1: 0, _p2: 0 };
    // Intervals in x, channels in y: no invocation divides its index.
    let max = rec.gpu().limits().max_compute_workgroups_per_dimension as usize;
    let gx = k.div_ceil(crate::gpu::WG_1D);
    if gx > max || c > max {
        return Err(GpuError::Invalid { op, detail: format!("{k} intervals of {c} channels exceed one dispatch") });
    }
    let key = KernelKey::new(&SHADER, "segment_sum");
    rec.dispatch_at(
        &SHADER,
        &key,
        &p,
        &[(1, feat.into()), (2, weight.into()), (5, order.into()), (6, intervals.into()), (7, out.into())],
        [gx as u32, c as u32, 1],
    )
}

/// CPU reference (f64 sums).
pub fn scatter_ref(feat: &[f32], c: usize, s: usize, weight: &[f32], cell: &[i32], cells: usize) -> Vec<f32> {
    let mut out = vec![0f64; c * cells];
    for (p, (&w, &k)) in weight.iter().zip(cell).enumerate() {
        if k >= 0 {
            for ch in 0..c {
                out[ch * cells + k as usize] += w as f64 * feat[ch * s + p % s] as f64;
            }
        }
    }
    out.into_iter().map(|v| v as f32).collect()
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::ops::testutil::{assert_close, gpu, rand_vec};
    use rand::{Rng, SeedableRng};

    struct Case {
        c: usize,
        s: usize,
        cells: usize,
        feat: Vec<f32>,
        weight: Vec<f32>,
        cell: Vec<i32>,
    }

    /// Many points per cell (contention) and a quarter of the points dropped.
    fn case(c: usize, s: usize, depth: usize, cells: usize) -> Case {
        let mut r = rand_chacha::ChaCha8Rng::seed_from_u64(5);
        let points = s * depth;
        let cell = (0..points).map(|_| if r.gen_bool(0.25) { -1 } else { r.gen_range(0..cells as i32) }).collect();
        Case { c, s, cells, feat: rand_vec(c * s, 6), weight: rand_vec(points, 7).iter().map(|v| v.abs()).collect(), cell }
    }

    fn run_atomic(mode: AtomicMode) {
        let Some(g) = gpu() else { return };
        let k = case(7, 333, 5, 97);
        let tf = g.upload(&[k.c, k.s], &k.feat).unwrap();
        let tw = g.upload(&[k.weight.len()], &k.weight).unwrap();
        let tc = g.upload_i32(&[k.cell.len()], &k.cell).unwrap();
        let out = g.empty(&[k.c, k.cells], DType::F32).unwrap();
        let mut rec = g.recorder();
        rec.zero(&out);
        match scatter_add(&mut rec, mode, &tf, &tw, &tc, &out) {
            Err(GpuError::MissingFeature { .. }) if mode == AtomicMode::Native => {
                assert!(!g.has_float_atomics());
                return;
            }
            r => r.unwrap(),
        }
        rec.submit().unwrap();
        // Atomic order is arbitrary: 1e-4.
        assert_close(
            &format!("scatter {mode:?}"),
            &g.read(&out).unwrap(),
            &scatter_ref(&k.feat, k.c, k.s, &k.weight, &k.cell, k.cells),
            1e-4,
        );
    }

    #[test]
    fn native_float_atomics() {
        run_atomic(AtomicMode::Native);
    }

    #[test]
    fn compare_exchange_fallback() {
        run_atomic(AtomicMode::CompareExchange);
    }

    #[test]
    fn segmented_sum_without_atomics() {
        let Some(g) = gpu() else { return };
        let k = case(5, 211, 4, 61);
        let iv = Intervals::from_cells(&k.cell, k.s);
        assert_eq!(iv.order.len(), k.cell.iter().filter(|&&c| c >= 0).count());
        assert!(iv.order.iter().all(|&[p, col]| col as usize == p as usize % k.s));
        let tf = g.upload(&[k.c, k.s], &k.feat).unwrap();
        let tw = g.upload(&[k.weight.len()], &k.weight).unwrap();
        let to = g.upload_u32(&[iv.order.len(), 2], iv.order.as_flattened()).unwrap();
        let flat: Vec<u32> = iv.intervals.iter().flatten().copied().collect();
        let ti = g.upload_u32(&[iv.intervals.len(), 4], &flat).unwrap();
        let out = g.empty(&[k.c, k.cells], DType::F32).unwrap();
        let mut rec = g.recorder();
        segment_sum(&mut rec, &tf, &tw, &to, &ti, &out).unwrap();
        rec.submit().unwrap();
        // Fixed order, but f32 against f64: 1e-5.
        assert_close("segment_sum", &g.read(&out).unwrap(), &scatter_ref(&k.feat, k.c, k.s, &k.weight, &k.cell, k.cells), 1e-5);
    }
}
