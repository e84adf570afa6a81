//! Kernel families. Each module owns one `shaders/<name>.wgsl`: its parameter
//! struct, its pipelines, its dispatch and the CPU reference its tests use.

use crate::gpu::{Binding, GpuError, Recorder, Result, ShaderSource, Tensor};

pub mod conv;
pub mod conv_transpose;
pub mod copy;
pub mod deform_conv;
pub mod elementwise;
pub mod layer_norm;
pub mod matmul;
pub mod ms_deform_attn;
pub mod patches;
pub mod pool;
pub mod scatter;
pub mod softmax;
pub mod winograd;

#[cfg(test)]
pub(crate) mod testutil;

/// Kernels that fuse an activation get `shaders/common.wgsl` prepended.
macro_rules! shader {
    ($name:literal, $params:ty) => {
        crate::gpu::ShaderSource {
            name: $name,
            body: include_str!(concat!("../../shaders/", $name, ".wgsl")),
            shared: "",
            params: || crate::gpu::wgsl_struct::<$params>("Params"),
        }
    };
    // With shared files of shaders/ in front of it: `bcast.wgsl`, the
    // subgroup-broadcast helpers; `texel_rows.wgsl`, an input read as texels.
    ($name:literal, $params:ty, [$($shared:literal),+]) => {
        crate::gpu::ShaderSource {
            name: $name,
            body: include_str!(concat!("../../shaders/", $name, ".wgsl")),
            shared: concat!($(include_str!(concat!("../../shaders/", $shared, ".wgsl")), "\n"),+),
            params: || crate::gpu::wgsl_struct::<$params>("Params"),
        }
    };
}
pub(crate) use shader;

/// Every shader the crate compiles, for offline validation.
pub fn all_shaders() -> Vec<ShaderSource> {
    vec![
        conv::SHADER,
        conv::BCAST_SHADER,
        conv_transpose::SHADER,
        copy::SHADER,
        deform_conv::SHADER,
        elementwise::SHADER,
        layer_norm::SHADER,
        matmul::SHADER,
        matmul::BCAST_SHADER,
        ms_deform_attn::SHADER,
        patches::SHADER,
        pool::SHADER,
        scatter::SHADER,
        scatter::SHADER_ATOMIC_F32,
        softmax::SHADER,
        winograd::SHADER,
    ]
}

/// Every kernel's parameter struct as Rust lays it out (leaf fields, size),
/// with the shader that binds it at group 0, binding 0, for checking the
/// two against each other.
pub fn param_layouts() -> Vec<(ShaderSource, Vec<crate::gpu::ParamField>, usize)> {
    fn of<T: crate::gpu::ParamLayout>(s: ShaderSource) -> (ShaderSource, Vec<crate::gpu::ParamField>, usize) {
        (s, T::leaves("", 0), std::mem::size_of::<T>())
    }
    vec![
        of::<conv::Params>(conv::SHADER),
        of::<conv::Params>(conv::BCAST_SHADER),
        of::<matmul::Params>(matmul::BCAST_SHADER),
        of::<conv_transpose::Params>(conv_transpose::SHADER),
        of::<copy::Params>(copy::SHADER),
        of::<deform_conv::Params>(deform_conv::SHADER),
        of::<elementwise::Params>(elementwise::SHADER),
        of::<layer_norm::Params>(layer_norm::SHADER),
        of::<matmul::Params>(matmul::SHADER),
        of::<ms_deform_attn::Params>(ms_deform_attn::SHADER),
        of::<patches::Params>(patches::SHADER),
        of::<pool::Params>(pool::SHADER),
        of::<scatter::Params>(scatter::SHADER),
        of::<scatter::Params>(scatter::SHADER_ATOMIC_F32),
        of::<softmax::Params>(softmax::SHADER),
        of::<winograd::Params>(winograd::SHADER),
    ]
}

/// Activation fused into a kernel's output (`ACT` in `shaders/common.wgsl`).
#[derive(Clone, Copy, Debug, PartialEq, Eq, Default)]
pub enum Act {
    #[default]
    None,
    Relu,
    Sigmoid,
    Gelu,
}

impl Act {
    pub fn code(self) -> u32 {
        match self {
            Act::None => 0,
            Act::Relu => 1,
            Act::Sigmoid => 2,
            Act::Gelu => 3,
        }
    }
    /// The CPU reference of the same activation.
    pub fn apply(self, x: f32) -> f32 {
        match self {
            Act::None => x,
            Act::Relu => x.max(0.0),
            Act::Sigmoid => 1.0 / (1.0 + (-x).exp()),
            Act::Gelu => 0.5 * x * (1.0 + erf(x / std::f32::consts::SQRT_2)),
        }
    }
}

/// erf for the CPU references, from libm (independent of the shader's fit).
pub fn erf(x: f32) -> f32 {
    libm::erf(x as f64) as f32
}

/// A binding that starts at element `start` of `t` and covers `len` elements,
/// beginning at the aligned offset at or below it; returns the binding and the
/// element offset of `start` inside it.
pub(crate) fn window<'a>(rec: &Recorder<'_>, t: &'a Tensor, start: usize, len: usize) -> (Binding<'a>, u32) {
    let align = rec.gpu().limits().min_storage_buffer_offset_alignment as u64;
    let byte_start = start as u64 * 4;
    let off = byte_start / align * align;
    // Round the end up to 16 bytes (within the buffer) so vec4 views cover it.
    let end = ((start + len) as u64 * 4).div_ceil(16) * 16;
    let end = end.min(t.buffer().size());
    let elem_off = ((byte_start - off) / 4) as u32;
    if off == 0 && end >= t.bytes() && t.buffer().size() <= rec.gpu().max_binding() {
        return (Binding::Whole(t), elem_off);
    }
    (Binding::Range { tensor: t, offset: off, size: end - off }, elem_off)
}

/// As [`window`], for a range a kernel reads as texels: a constant with texels
/// of its own (`Gpu::upload_constant`) is bound whole from its start, so the
/// offset counts from its first element and the pass copies nothing.
pub(crate) fn texel_window<'a>(rec: &Recorder<'_>, t: &'a Tensor, start: usize, len: usize) -> (Binding<'a>, u32) {
    if t.texels.is_some() {
        return (Binding::Texels { tensor: t, offset: 0, size: t.bytes() }, start as u32);
    }
    let (b, off) = window(rec, t, start, len);
    (b.texels(), off)
}

/// Whether the adapter runs the subgroup-broadcast kernels (conv_bcast,
/// matmul_bcast): CPU tuning, and subgroups of exactly one 8-wide workgroup.
pub(crate) fn bcast_supported(gpu: &crate::gpu::Gpu) -> bool {
    let info = gpu.info();
    gpu.tuning() == crate::gpu::Tuning::Cpu
        && gpu.features().contains(wgpu::Features::SUBGROUP)
        && (info.subgroup_min_size, info.subgroup_max_size) == (8, 8)
}

/// Groups of eight (rows, output channels) per workgroup of a broadcast
/// kernel: as many as `rows` fill, since padding wastes multiplies.
pub(crate) fn bcast_groups(rows: usize) -> usize {
    match rows {
        0..=8 => 1,
        9..=16 => 2,
        _ => 4,
    }
}

/// `flags` bits of kernels that split a reduction over dispatches (conv2d's
/// input-channel runs, matmul's K chunks): continue from the partial sums in
/// the output; this is the last part (apply bias and activation).
pub(crate) const CONTINUE: u32 = 1;
pub(crate) const LAST: u32 = 2;

/// The epilogue of the broadcast kernels as `Params.flags` bits (`EPI_*` in
/// shaders/bcast.wgsl): a bias (by column, or by row with `bias_rows`), a
/// residual, and the activation's code in bits 8-9.
pub(crate) fn epilogue_flags(bias: bool, res: bool, bias_rows: bool, act: Act) -> u32 {
    (bias as u32) << 3 | (res as u32) << 4 | (bias_rows as u32) << 5 | act.code() << 8
}

pub(crate) fn shape_err(op: &'static str, detail: String) -> GpuError {
    GpuError::Shape { op, detail }
}

pub(crate) fn div_ceil(a: usize, b: usize) -> u32 {
    a.div_ceil(b) as u32
}

/// Workgroups over an output image of `rows` × `cols` for `planes` (a kernel
/// of [`crate::gpu::WG_ROW`] lanes along its rows), after checking the limit
/// on rows and planes.
pub(crate) fn row_grid(rec: &Recorder<'_>, op: &'static str, cols: usize, rows: usize, planes: usize) -> Result<[u32; 3]> {
    let max = rec.gpu().limits().max_compute_workgroups_per_dimension as usize;
    if rows.max(planes) > max {
        return Err(GpuError::Invalid { op, detail: format!("{rows} rows or {planes} planes: more than {max} workgroups") });
    }
    Ok([div_ceil(cols, crate::gpu::WG_ROW), rows as u32, planes as u32])
}

/// Calls `f(rec, first, count)` over `planes` in runs of at most one grid
/// dimension (kernels with planes in the grid's z, from a `plane0` parameter).
pub(crate) fn plane_runs(
    rec: &mut Recorder<'_>,
    planes: usize,
    mut f: impl FnMut(&mut Recorder<'_>, usize, usize) -> Result<()>,
) -> Result<()> {
    let max = rec.gpu().limits().max_compute_workgroups_per_dimension as usize;
    let mut p0 = 0;
    while p0 < planes {
        let run = (planes - p0).min(max);
        f(rec, p0, run)?;
        p0 += run;
    }
    Ok(())
}

/// Workgroups for `total` invocations of a 1-D kernel ([`crate::gpu::WG_1D`]
/// lanes, its index from `linear_index` in `shaders/common.wgsl`).
pub(crate) fn grid_1d(rec: &Recorder<'_>, total: usize) -> Result<[u32; 3]> {
    let max = rec.gpu().limits().max_compute_workgroups_per_dimension as usize;
    let groups = total.div_ceil(crate::gpu::WG_1D);
    let x = groups.min(max);
    let y = groups.div_ceil(x.max(1));
    if y > max || total > u32::MAX as usize {
        return Err(GpuError::Invalid { op: "dispatch", detail: format!("{total} invocations exceed one dispatch") });
    }
    Ok([x as u32, y as u32, 1])
}
