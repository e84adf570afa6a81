//! Sum voxel pooling of the lifted volume (height_prob ⊗ context) into the BEV
//! grid. For a fixed camera the cell of every frustum point never changes, so
//! the points are sorted by cell once and pooled as segmented sums (no
//! atomics, a fixed summation order); the atomic scatter-add is the
//! alternative for callers that change cameras every frame.

use super::layers::Result;
use crate::gpu::{DType, Gpu, Recorder, Tensor};
use crate::ops::scatter::{scatter_add, segment_sum, AtomicMode, Intervals};

/// Per-camera pooling plan on the GPU.
pub struct PoolPlan {
    cells: Tensor,
    order: Tensor,
    intervals: Tensor,
    pub kept_points: usize,
}

impl PoolPlan {
    /// `cells[p]` for every frustum point, over a feature map of `s` pixels.
    /// Every buffer is sized for the most any camera can need (all frustum
    /// points kept, one interval each), so a new camera's plan takes the
    /// buffers its predecessor gave back instead of allocating.
    pub fn new(gpu: &Gpu, cells: &[i32], s: usize) -> Result<PoolPlan> {
        let iv = Intervals::from_cells(cells, s);
        let cap = cells.len().max(1);
        let mut order = vec![0u32; cap * 2];
        order[..iv.order.len() * 2].copy_from_slice(iv.order.as_flattened());
        let mut flat = vec![0u32; cap * 4];
        for (dst, src) in flat.chunks_exact_mut(4).zip(&iv.intervals) {
            dst.copy_from_slice(src);
        }
        let intervals = gpu.upload_u32(&[cap, 4], &flat)?;
        Ok(PoolPlan {
            cells: gpu.upload_i32(&[cells.len()], cells)?,
            order: gpu.upload_u32(&[cap, 2], &order)?.leading(iv.order.len().max(1)).expect("within capacity"),
            intervals: intervals.leading(iv.intervals.len()).expect("within capacity"),
            kept_points: iv.order.len(),
        })
    }
}

#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum PoolMode {
    /// Segmented sums over the precomputed intervals.
    Segments,
    /// Atomic scatter-add (native float atomics where offered).
    Atomic,
}

/// context [1, C, h, w], height_prob [1, D, h, w] → BEV [1, C, Y, X].
pub fn voxel_pool(
    rec: &mut Recorder<'_>,
    plan: &PoolPlan,
    mode: PoolMode,
    context: &Tensor,
    prob: &Tensor,
    grid: (usize, usize),
) -> Result<Tensor> {
    let s = context.shape();
    let (c, hw) = (s[1], s[2] * s[3]);
    let feat = context.reshape(&[c, hw]).expect("batch 1");
    let weight = prob.reshape(&[prob.numel()]).expect("same size");
    let out = rec.gpu().empty(&[c, grid.0 * grid.1], DType::F32)?;
    match mode {
        PoolMode::Segments if plan.kept_points > 0 => segment_sum(rec, &feat, &weight, &plan.order, &plan.intervals, &out)?,
        PoolMode::Segments => rec.zero(&out),
        PoolMode::Atomic => {
            rec.zero(&out);
            scatter_add(rec, AtomicMode::Auto, &feat, &weight, &plan.cells, &out)?;
        }
    }
    Ok(out.reshape(&[1, c, grid.0, grid.1]).expect("same size"))
}
