//! 2-D convolution, NCHW: `shaders/conv.wgsl`. Any kernel size, stride,
//! padding, dilation and groups, with fused bias, residual add and activation
//! (`out = act(conv(x, w) + bias + res)`, the order of a ResNet block's tail).

use crate::gpu::gpu_params;

use super::copy::{copy_strided, Strided};
use super::matmul::{Matmul, Region};
use super::patches;
use super::winograd::{self, WinogradWeights};
use super::{bcast_groups, bcast_supported, div_ceil, epilogue_flags, shader, shape_err, texel_window, window, Act, CONTINUE, LAST};
use crate::gpu::{Binding, DType, GpuError, KernelKey, Recorder, Result, ShaderSource, Tensor, Tuning};

pub const SHADER: ShaderSource = shader!("conv", Params);
/// The CPU drivers' kernels for 3×3, 7×7 and 1×1 convolutions (one SIMD group
/// per workgroup, weights shared by subgroup broadcast).
pub const BCAST_SHADER: ShaderSource = shader!("conv_bcast", Params, ["bcast", "texel_rows"]);

const TCO: usize = 8;
/// Output pixels per invocation (one row segment) and invocations per workgroup.
const PX: usize = 8;
/// Lanes per workgroup, by tuning (the shader's `WG`).
fn lanes(t: Tuning) -> usize {
    match t {
        Tuning::Cpu => 8,
        Tuning::Gpu => 64,
    }
}

gpu_params! {
/// The geometry every convolution kernel's parameter struct starts with
/// (same field order in conv, conv_transpose and deform_conv .wgsl).
pub(crate) struct ConvGeom {
    cin: u32,
    h: u32,
    w: u32,
    cout: u32,
    oh: u32,
    ow: u32,
    kh: u32,
    kw: u32,
    sh: u32,
    sw: u32,
    ph: u32,
    pw: u32,
    dh: u32,
    dw: u32,
    groups: u32,
}
}

impl ConvGeom {
    /// Input [n, cin, h, w], output channels and size, kernel size, and the
    /// stride / padding / dilation pairs and groups.
    #[allow(clippy::too_many_arguments)]
    pub(crate) fn new(
        x: [usize; 4],
        cout: usize,
        out: (usize, usize),
        kernel: (usize, usize),
        stride: [usize; 2],
        padding: [usize; 2],
        dilation: [usize; 2],
        groups: usize,
    ) -> ConvGeom {
        let u = |v: usize| v as u32;
        ConvGeom {
            cin: u(x[1]),
            h: u(x[2]),
            w: u(x[3]),
            cout: u(cout),
            oh: u(out.0),
            ow: u(out.1),
            kh: u(kernel.0),
            kw: u(kernel.1),
            sh: u(stride[0]),
            sw: u(stride[1]),
            ph: u(padding[0]),
            pw: u(padding[1]),
            dh: u(dilation[0]),
            dw: u(dilation[1]),
            groups: u(groups),
        }
    }
}

gpu_params! {
pub(crate) struct Params {
    geom: ConvGeom,
    co_blocks: u32,
    /// Element offsets of the first batch inside each binding (windows of
    /// tensors larger than one binding start at an aligned byte offset).
    x_off: u32,
    res_off: u32,
    out_off: u32,
    /// The weight window: first block, input channel range, the vec4 index of
    /// its start in the packed weights, and bit 0: continue from `out`, bit 1:
    /// last input channels (add bias and residual, apply the activation),
    /// bit 2: dilated 3-wide rows take the strided segment path.
    blk0: u32,
    ci0: u32,
    ci1: u32,
    w_base: u32,
    /// vec4s from one channel block's weights to the next.
    w_stride: u32,
    flags: u32,
}
}

const STRIDED_SEGMENT: u32 = 4;
/// vec4s in one weight window: the shader's `array<vec4<f32>, 4096>`.
const WINDOW_VEC4: usize = 4096;

/// Convolution attributes, as in `torch.nn.Conv2d`.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct Conv2d {
    pub stride: [usize; 2],
    pub padding: [usize; 2],
    pub dilation: [usize; 2],
    pub groups: usize,
    pub act: Act,
}

impl Default for Conv2d {
    fn default() -> Self {
        Conv2d { stride: [1, 1], padding: [0, 0], dilation: [1, 1], groups: 1, act: Act::None }
    }
}

/// Convolution weights in the kernel's packed layout: for every group and
/// block of eight output channels, [cin/groups, kh, kw] taps of two vec4s
/// (channels 0–3 and 4–7 of the block), zero-padded to a multiple of eight
/// channels per group. Blocks follow each other every [`block_stride`] vec4s
/// (a multiple of 256 bytes, the largest uniform offset alignment), so the
/// weights one dispatch reads are one aligned window. `dims` is the PyTorch
/// shape [cout, cin/groups, kh, kw].
pub struct ConvWeights {
    /// The general kernel's layout; left out when the broadcast kernel runs
    /// every convolution these weights were uploaded for.
    tensor: Option<Tensor>,
    pub dims: [usize; 4],
    pub groups: usize,
    windows: Vec<Window>,
    /// The same weights for `conv_bcast.wgsl`, on adapters that run it.
    bcast: Option<BcastWeights>,
    /// Transformed for Winograd, where the convolution takes it (then the
    /// only layout kept).
    pub(crate) winograd: Option<WinogradWeights>,
}

/// Which kernel of `conv_bcast.wgsl` a weight shape takes, or `Rows`: a
/// 1×1 over whole vec4s of input channels (one group) as `matmul_bcast.wgsl`'s
/// product of the weights, row-major [cout, cin], with each image's
/// [cin, h·w]. That kernel reads both operands as texels, which CPU drivers
/// load without a per-lane gather: 28.2 against k1's 24.4 GFLOP/s at
/// 128→128 on 80×144 (lavapipe, Zen 3).
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
enum BcastKind {
    K3,
    K7,
    K1,
    Rows,
}

/// Weights in `conv_bcast.wgsl`'s layout: per group and block of output
/// channels (`channels_per_block`) in 8·rl lanes, one vec4 per output channel
/// and step of the sum (k3: input
/// channel and kernel row, the vec4 holding the row's three taps; k7: the
/// same with two vec4s, taps 0–3 and 4–6; k1: four input channels),
/// zero-padded.
struct BcastWeights {
    tensor: Tensor,
    kind: BcastKind,
    rl: usize,
    /// vec4s from one block to the next.
    stride: usize,
}

impl BcastWeights {
    fn kind(dims: [usize; 4]) -> Option<BcastKind> {
        match (dims[2], dims[3]) {
            // 2×2 (SECONDFPN's downsampling at stride 2) as k3 with a zero
            // third tap: half again its own multiplies, against gathering
            // its patches (a copy of the input, dearer).
            (3, 3) | (2, 2) => Some(BcastKind::K3),
            (7, 7) => Some(BcastKind::K7),
            (1, 1) => Some(BcastKind::K1),
            _ => None,
        }
    }

    /// 8·rl, but four for k3 with one channel group: its blocks fold over
    /// eight pixels per lane (`k3_row_fold`), lanes 4–7 holding zeros.
    fn channels_per_block(kind: BcastKind, rl: usize) -> usize {
        if kind == BcastKind::K3 && rl == 1 {
            4
        } else {
            8 * rl
        }
    }

    fn pack(dims: [usize; 4], groups: usize, w: &[f32]) -> Option<(Vec<f32>, BcastKind, usize, usize)> {
        let kind = Self::kind(dims)?;
        let [cout, cin_g, kh, kw] = dims;
        if kind == BcastKind::K1 && groups == 1 && cin_g.is_multiple_of(4) {
            // PyTorch's layout already is the product's left operand.
            return Some((w.to_vec(), BcastKind::Rows, bcast_groups(cout), cin_g));
        }
        let cout_g = cout / groups;
        let rl = match kind {
            // k7 takes two groups (eight pixels per lane) from nine channels
            // on: 48 channels in three blocks of 16 rather than two of 32, a
            // quarter of them empty (the BEV trunk's stem), and every stem of
            // a model one compiled variant (about a second each on a CPU
            // driver's first frame).
            BcastKind::K7 if cout_g > 8 => 2,
            _ => bcast_groups(cout_g),
        };
        let cb = 8 * rl;
        let chb = BcastWeights::channels_per_block(kind, rl);
        let blocks = cout_g.div_ceil(chb);
        let steps = match kind {
            BcastKind::K3 => cin_g * kh,
            BcastKind::K7 => cin_g * 7 * 2,
            BcastKind::K1 | BcastKind::Rows => cin_g.div_ceil(4),
        };
        let stride = steps * cb;
        let mut out = vec![0f32; groups * blocks * stride * 4];
        for co in 0..cout {
            let (g, c) = (co / cout_g, co % cout_g);
            let base = (g * blocks + c / chb) * stride;
            for ci in 0..cin_g {
                for ky in 0..kh {
                    for kx in 0..kw {
                        let v = w[((co * cin_g + ci) * kh + ky) * kw + kx];
                        let (step, lane) = match kind {
                            BcastKind::K3 => (ci * kh + ky, kx),
                            BcastKind::K7 => ((ci * 7 + ky) * 2 + kx / 4, kx % 4),
                            BcastKind::K1 | BcastKind::Rows => (ci / 4, ci % 4),
                        };
                        out[(base + step * cb + c % chb) * 4 + lane] = v;
                    }
                }
            }
        }
        Some((out, kind, rl, stride))
    }
}

/// Blocks of eight output channels over all groups.
fn co_blocks_total(dims: [usize; 4], groups: usize) -> usize {
    groups * (dims[0] / groups.max(1)).div_ceil(TCO)
}

/// vec4s from one block of eight output channels to the next: the block's
/// weights rounded up to 16 vec4s (256 bytes).
fn block_stride(dims: [usize; 4]) -> usize {
    (dims[1] * dims[2] * dims[3] * 2).div_ceil(16) * 16
}

/// The weights of one dispatch: blocks [blk0, blk0 + blocks) over input
/// channels [ci0, ci1), starting at vec4 `start` of the packed weights.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
struct Window {
    blk0: usize,
    blocks: usize,
    ci0: usize,
    ci1: usize,
    start: usize,
}

impl ConvWeights {
    /// Packs PyTorch-layout weights (`[cout, cin/groups, kh, kw]`, row-major).
    /// The result ends at least one window past the last window's start.
    pub fn pack(dims: [usize; 4], groups: usize, w: &[f32]) -> Vec<f32> {
        let [cout, cin_g, kh, kw] = dims;
        let ksz = kh * kw;
        let cout_g = cout / groups.max(1);
        let blocks = cout_g.div_ceil(TCO);
        let stride = block_stride(dims);
        let used = groups * blocks * stride;
        let last = Self::plan(dims, groups).last().map(|w| w.start).unwrap_or(0);
        let mut out = vec![0f32; used.max(last + WINDOW_VEC4) * 4];
        for co in 0..cout {
            let (g, c) = (co / cout_g, co % cout_g);
            let blk = g * blocks + c / TCO;
            for ci in 0..cin_g {
                for k in 0..ksz {
                    let vec = blk * stride + (ci * ksz + k) * 2 + (c % TCO) / 4;
                    out[vec * 4 + c % 4] = w[(co * cin_g + ci) * ksz + k];
                }
            }
        }
        out
    }

    /// Splits the weights into windows: as many whole blocks as fit, or, for
    /// a block larger than a window, runs of its input channels.
    fn plan(dims: [usize; 4], groups: usize) -> Vec<Window> {
        let [_, cin_g, kh, kw] = dims;
        let ksz = kh * kw;
        let total = co_blocks_total(dims, groups);
        let stride = block_stride(dims);
        let mut out = Vec::new();
        if stride <= WINDOW_VEC4 {
            let fit = WINDOW_VEC4 / stride;
            for blk0 in (0..total).step_by(fit) {
                out.push(Window { blk0, blocks: fit.min(total - blk0), ci0: 0, ci1: cin_g, start: blk0 * stride });
            }
        } else {
            // Runs of a multiple of 8 input channels start 256-byte aligned.
            let ci_per = WINDOW_VEC4 / (ksz * 2) / 8 * 8;
            for blk in 0..total {
                for ci0 in (0..cin_g).step_by(ci_per) {
                    let start = blk * stride + ci0 * ksz * 2;
                    out.push(Window { blk0: blk, blocks: 1, ci0, ci1: (ci0 + ci_per).min(cin_g), start });
                }
            }
        }
        out
    }

    pub fn upload(gpu: &crate::gpu::Gpu, dims: [usize; 4], groups: usize, w: &[f32]) -> Result<ConvWeights> {
        Self::upload_for(gpu, dims, groups, w, None)
    }

    /// As [`ConvWeights::upload`], for one convolution's attributes: where
    /// those alone decide that the broadcast kernel runs it (3×3 and 7×7),
    /// only its layout is kept rather than both; where the convolution
    /// gathers its patches, the broadcast layout is k1's of the folded weights.
    pub fn upload_for(gpu: &crate::gpu::Gpu, dims: [usize; 4], groups: usize, w: &[f32], spec: Option<&Conv2d>) -> Result<ConvWeights> {
        let n: usize = dims.iter().product();
        if w.len() != n || groups == 0 || !dims[0].is_multiple_of(groups) {
            return Err(shape_err("conv2d", format!("weights of {} values for shape {dims:?} with {groups} groups", w.len())));
        }
        if dims[2] * dims[3] * 16 > WINDOW_VEC4 {
            return Err(shape_err("conv2d", format!("a {}×{} kernel exceeds one weight window", dims[2], dims[3])));
        }
        if spec.is_some_and(|c| c.groups == groups && winograd::takes(gpu, dims, c)) {
            let winograd = Some(WinogradWeights::upload(gpu, dims, w)?);
            return Ok(ConvWeights { tensor: None, dims, groups, windows: Vec::new(), bcast: None, winograd });
        }
        // A convolution that gathers its patches (see `Conv2d::gathers`) runs
        // k1 on them: the weights as [cout, cin·kh·kw, 1, 1], the same order.
        let folded = [dims[0], dims[1] * dims[2] * dims[3], 1, 1];
        let packed = match (bcast_supported(gpu), spec) {
            (false, _) => None,
            (true, Some(c)) if c.gathers(dims) && groups == 1 && !c.runs_direct(dims) => BcastWeights::pack(folded, 1, w),
            (true, _) => BcastWeights::pack(dims, groups, w),
        };
        let bcast = match packed {
            Some((data, kind, rl, stride)) => Some(BcastWeights { tensor: gpu.upload_texels(&[data.len()], &data)?, kind, rl, stride }),
            None => None,
        };
        let bcast_only = match (&bcast, spec) {
            (Some(b), Some(c)) => BcastWeights::kind(dims) == Some(b.kind) && c.groups == groups && c.runs_direct(dims),
            _ => false,
        };
        let tensor = if bcast_only {
            None
        } else {
            let packed = Self::pack(dims, groups, w);
            Some(gpu.upload(&[packed.len()], &packed)?)
        };
        Ok(ConvWeights { tensor, dims, groups, windows: Self::plan(dims, groups), bcast, winograd: None })
    }

    /// Whether these weights run as a Winograd convolution.
    pub fn runs_winograd(&self) -> bool {
        self.winograd.is_some()
    }
}

/// Shape of a 4-D tensor, or a message naming the role.
pub(crate) fn dims4(op: &'static str, role: &str, t: &Tensor) -> Result<[usize; 4]> {
    match t.shape() {
        &[a, b, c, d] => Ok([a, b, c, d]),
        s => Err(shape_err(op, format!("{role} must be 4-D (N, C, H, W), got {s:?}"))),
    }
}

impl Conv2d {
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
    pub fn dilation(mut self, d: usize) -> Self {
        self.dilation = [d, d];
        self
    }
    pub fn groups(mut self, g: usize) -> Self {
        self.groups = g;
        self
    }
    pub fn act(mut self, a: Act) -> Self {
        self.act = a;
        self
    }

    /// Output height and width for an input and kernel size, or None when the
    /// kernel does not fit.
    pub fn out_hw(&self, h: usize, w: usize, kh: usize, kw: usize) -> Option<(usize, usize)> {
        let eff = |i: usize, k: usize, s: usize, p: usize, d: usize| {
            let span = d * (k - 1) + 1;
            (i + 2 * p >= span && s > 0).then(|| (i + 2 * p - span) / s + 1)
        };
        Some((
            eff(h, kh, self.stride[0], self.padding[0], self.dilation[0])?,
            eff(w, kw, self.stride[1], self.padding[1], self.dilation[1])?,
        ))
    }

    /// Checks shapes; returns (x dims, weight dims, output h, w).
    fn check(
        &self,
        x: &Tensor,
        w: &ConvWeights,
        bias: Option<&Tensor>,
        res: Option<&Tensor>,
        out: &Tensor,
    ) -> Result<([usize; 4], [usize; 4], usize, usize)> {
        let op = "conv2d";
        let xd = dims4(op, "input", x)?;
        let wd = w.dims;
        let g = self.groups;
        if w.groups != g {
            return Err(GpuError::Invalid { op, detail: format!("weights packed for {} groups, convolution has {g}", w.groups) });
        }
        if g == 0 || xd[1] % g != 0 || !wd[0].is_multiple_of(g) {
            return Err(GpuError::Invalid {
                op,
                detail: format!("groups {g} must divide input channels {} and output channels {}", xd[1], wd[0]),
            });
        }
        if wd[1] * g != xd[1] {
            return Err(shape_err(
                op,
                format!("weight {:?} expects {} input channels, input {:?} has {}", wd, wd[1] * g, x.shape(), xd[1]),
            ));
        }
        if self.stride.contains(&0) || self.dilation.contains(&0) {
            return Err(GpuError::Invalid {
                op,
                detail: format!("stride {:?} and dilation {:?} must be positive", self.stride, self.dilation),
            });
        }
        let (oh, ow) = self.out_hw(xd[2], xd[3], wd[2], wd[3]).ok_or_else(|| {
            shape_err(
                op,
                format!(
                    "kernel {}x{} (dilation {:?}) does not fit input {}x{} with padding {:?}",
                    wd[2], wd[3], self.dilation, xd[2], xd[3], self.padding
                ),
            )
        })?;
        let want = [xd[0], wd[0], oh, ow];
        if out.shape() != want {
            return Err(shape_err(op, format!("output {:?} should be {want:?}", out.shape())));
        }
        if let Some(b) = bias {
            if b.numel() != wd[0] {
                return Err(shape_err(op, format!("bias has {} elements for {} output channels", b.numel(), wd[0])));
            }
        }
        if let Some(r) = res {
            if r.shape() != want {
                return Err(shape_err(op, format!("residual {:?} should be {want:?}", r.shape())));
            }
        }
        Ok((xd, wd, oh, ow))
    }

    /// Records `out = act(conv(x, w) + bias + res)`. Batches are processed in
    /// windows when input or output exceed one storage binding.
    pub fn record(
        &self,
        rec: &mut Recorder<'_>,
        x: &Tensor,
        w: &ConvWeights,
        bias: Option<&Tensor>,
        res: Option<&Tensor>,
        out: &Tensor,
    ) -> Result<()> {
        let (xd, wd, oh, ow) = self.check(x, w, bias, res, out)?;
        if let Some(ww) = &w.winograd {
            if self.stride != [1, 1] || self.dilation != [1, 1] {
                return Err(GpuError::Invalid {
                    op: "conv2d",
                    detail: format!("weights transformed for a Winograd convolution, not for {self:?}"),
                });
            }
            return winograd::record(self, rec, x, ww, bias, res, out, (oh, ow));
        }
        if let Some(bw) = &w.bcast {
            if bw.kind == BcastKind::Rows && wd[2..] == [1, 1] && self.bcast_stride(BcastKind::K1, xd).is_some() && self.groups == 1 {
                return self.record_rows(rec, x, bw, bias, res, out, wd[0], xd[1], xd[2] * xd[3]);
            }
            // Folded weights (k1 layout of a larger kernel) only serve gathered patches.
            let direct = (BcastWeights::kind(wd) == Some(bw.kind)).then(|| self.bcast_stride(bw.kind, xd)).flatten();
            if let Some(sw) = direct {
                return self.record_bcast(rec, x, wd, bw, sw, bias, res, out, (oh, ow));
            }
            // The copies bind whole tensors (the general kernel windows larger ones).
            let max = rec.gpu().max_binding();
            let cols = (xd[0] * wd[1] * wd[2] * wd[3] * (oh * ow).next_multiple_of(4) * 4) as u64;
            let fits = [x.bytes(), out.bytes(), cols].iter().all(|&b| b <= max);
            if matches!(bw.kind, BcastKind::K1 | BcastKind::Rows) && fits && self.gathers(wd) {
                return self.record_gathered(rec, x, w, bw, bias, res, out, (oh, ow));
            }
        }
        let Some(wt) = &w.tensor else {
            return Err(GpuError::Invalid {
                op: "conv2d",
                detail: format!("weights uploaded for another convolution than {self:?} (the broadcast kernel's only)"),
            });
        };
        let tuning = rec.gpu().tuning();
        let wg = lanes(tuning);
        let key = KernelKey::new(&SHADER, "main")
            .with("HAS_BIAS", bias.is_some() as u32)
            .with("HAS_RES", res.is_some() as u32)
            .with("ACT", self.act.code())
            .with("UNIFORM_WEIGHTS", (tuning == Tuning::Cpu) as u32)
            .with("WG", wg as u32);
        // CPU tuning: one dispatch per weight window; GPU tuning: one for all.
        let all = [Window { blk0: 0, blocks: co_blocks_total(wd, self.groups), ci0: 0, ci1: wd[1], start: 0 }];
        let windows: &[Window] = if tuning == Tuning::Cpu { &w.windows } else { &all };
        let (ws, _) = window(rec, wt, 0, wt.numel());
        let x_img = xd[1] * xd[2] * xd[3];
        let o_img = wd[0] * oh * ow;
        let max = rec.gpu().max_binding() as usize / 4 - 64;
        let per = (max / x_img.max(o_img)).min(xd[0]).min(rec.gpu().limits().max_compute_workgroups_per_dimension as usize);
        if per == 0 {
            return Err(GpuError::BindingTooLarge { op: "conv2d", bytes: (x_img.max(o_img) * 4) as u64, limit: rec.gpu().max_binding() });
        }
        let co_blocks = (wd[0] / self.groups).div_ceil(TCO);
        // As the shader tiles rows: 3-wide stride-1 kernels take every
        // dilation-th pixel per lane, unless rows narrower than 8 dilations
        // leave so many lanes idle that the plain path (2.4 times the loads
        // per tile, measured ~1.6 times the time) is cheaper.
        let (seg, d) = (self.stride[1] == 1 && wd[3] == 3, self.dilation[1]);
        let strided_segment = seg && d > 1 && 10 * ow.div_ceil(PX * d) * d <= 16 * ow.div_ceil(PX);
        let pstep = if seg && (d == 1 || strided_segment) { d } else { 1 };
        let tiles_per_row = ow.div_ceil(PX * pstep) * pstep;
        // Unused bindings still need a buffer: the weight stands in.
        let (bb, _) = match bias {
            Some(b) => window(rec, b, 0, b.numel()),
            None => window(rec, wt, 0, 1),
        };
        let mut n0 = 0;
        while n0 < xd[0] {
            let nb = per.min(xd[0] - n0);
            let (xb, x_off) = window(rec, x, n0 * x_img, nb * x_img);
            let (ob, out_off) = window(rec, out, n0 * o_img, nb * o_img);
            let (rb, res_off) = match res {
                Some(r) => window(rec, r, n0 * o_img, nb * o_img),
                None => (bb, 0),
            };
            let geom = ConvGeom::new(xd, wd[0], (oh, ow), (wd[2], wd[3]), self.stride, self.padding, self.dilation, self.groups);
            for win in windows {
                let flags = if win.ci0 > 0 { CONTINUE } else { 0 }
                    | if win.ci1 == wd[1] { LAST } else { 0 }
                    | if strided_segment { STRIDED_SEGMENT } else { 0 };
                let p = Params {
                    geom,
                    co_blocks: co_blocks as u32,
                    x_off,
                    res_off,
                    out_off,
                    blk0: win.blk0 as u32,
                    ci0: win.ci0 as u32,
                    ci1: win.ci1 as u32,
                    w_base: win.start as u32,
                    w_stride: block_stride(wd) as u32,
                    flags,
                };
                let wb = Binding::Uniform { tensor: wt, offset: win.start as u64 * 16, size: WINDOW_VEC4 as u64 * 16 };
                let groups = [div_ceil(oh * tiles_per_row, wg), win.blocks as u32, nb as u32];
                rec.dispatch(&SHADER, &key, &p, &[xb, wb, bb, rb, ob, ws], groups)?;
            }
            n0 += nb;
        }
        Ok(())
    }
}

impl Conv2d {
    /// Whether this convolution reads each input pixel at most once, so that
    /// on CPU drivers it can run as k1 over its gathered patches (copies, no
    /// compiled kernel of its own): a 1×1 at any stride, or kernel = stride
    /// (SECONDFPN's downsampling), without padding, dilation or groups.
    fn gathers(&self, dims: [usize; 4]) -> bool {
        let k = [dims[2], dims[3]];
        (k == [1, 1] || self.stride == k) && self.padding == [0, 0] && self.dilation == [1, 1] && self.groups == 1
    }

    /// `out = act(W · patches(x) + bias + res)`: the patches gathered into
    /// [n, cin·kh·kw, 1, p] (feature ci·kh·kw + ky·kw + kx, the reference's
    /// order of the sum; p = oh·ow rounded up to whole vec4s), then k1 with
    /// the folded weights. Where p > oh·ow, the output (and residual) go
    /// through padded copies; the padding pixels are computed and dropped.
    #[allow(clippy::too_many_arguments)]
    fn record_gathered(
        &self,
        rec: &mut Recorder<'_>,
        x: &Tensor,
        w: &ConvWeights,
        bw: &BcastWeights,
        bias: Option<&Tensor>,
        res: Option<&Tensor>,
        out: &Tensor,
        (oh, ow): (usize, usize),
    ) -> Result<()> {
        let [n, cin, h, wi] = dims4("conv2d", "input", x)?;
        let [cout, _, kh, kw] = w.dims;
        let (hw, feats) = (oh * ow, cin * kh * kw);
        let p = hw.next_multiple_of(4);
        let shape = [n, cin, kh, kw, oh, ow];
        let cols = rec.gpu().empty(&[n, feats, 1, p], DType::F32)?;
        let src = Strided { offset: 0, strides: vec![cin * h * wi, h * wi, wi, 1, self.stride[0] * wi, self.stride[1]] };
        let dst = Strided { offset: 0, strides: vec![feats * p, kh * kw * p, kw * p, p, ow, 1] };
        match patches::fits(rec.gpu(), [n, cin, h, wi], [kh, kw], self.stride) {
            true => patches::gather(rec, x, [kh, kw], self.stride, &cols)?,
            false => copy_strided(rec, x, &src, &cols, &dst, &shape)?,
        }
        let k1 = Conv2d { act: self.act, ..Conv2d::default() };
        let folded = [cout, feats, 1, 1];
        let pointwise = |rec: &mut Recorder<'_>, res: Option<&Tensor>, out: &Tensor| match bw.kind {
            BcastKind::Rows => k1.record_rows(rec, &cols, bw, bias, res, out, cout, feats, p),
            _ => k1.record_bcast(rec, &cols, folded, bw, 1, bias, res, out, (1, p)),
        };
        if p == hw {
            return pointwise(rec, res, out);
        }
        // [n, cout, hw] in and out of [n, cout, p].
        let (plain, padded) = (Strided::contiguous(&[n, cout, hw]), Strided { offset: 0, strides: vec![cout * p, p, 1] });
        let res_p = match res {
            Some(r) => {
                let t = rec.gpu().empty(&[n, cout, 1, p], DType::F32)?;
                copy_strided(rec, r, &plain, &t, &padded, &[n, cout, hw])?;
                Some(t)
            }
            None => None,
        };
        let out_p = rec.gpu().empty(&[n, cout, 1, p], DType::F32)?;
        pointwise(rec, res_p.as_ref(), &out_p)?;
        copy_strided(rec, &out_p, &padded, out, &plain, &[n, cout, hw])
    }

    /// Whether `conv_bcast.wgsl` k3 or k7 runs this convolution with weights
    /// of `dims` whatever its input (2×2 at stride 2 among them, rather than
    /// gathering its patches).
    fn runs_direct(&self, dims: [usize; 4]) -> bool {
        BcastWeights::kind(dims).is_some_and(|k| k != BcastKind::K1 && self.bcast_stride(k, [0; 4]).is_some())
    }

    /// The horizontal stride `conv_bcast.wgsl` runs this convolution with,
    /// if it does: k3 at stride 1 (any dilation) or 2 (undilated), k7 at
    /// stride 1 or 2 (undilated), k1 at stride 1 without padding on images
    /// of whole vec4s.
    fn bcast_stride(&self, kind: BcastKind, xd: [usize; 4]) -> Option<u32> {
        match kind {
            BcastKind::K3 => match (self.stride[1], self.dilation[1]) {
                (1, _) => Some(1),
                (2, 1) => Some(2),
                _ => None,
            },
            BcastKind::K7 => (self.dilation == [1, 1] && (1..=2).contains(&self.stride[1])).then_some(self.stride[1] as u32),
            BcastKind::K1 | BcastKind::Rows => {
                (self.stride == [1, 1] && self.padding == [0, 0] && (xd[2] * xd[3]).is_multiple_of(4)).then_some(1)
            }
        }
    }

    /// `out = act(W · x + bias + res)` for each image of x ([n, cin, h, w]
    /// with hw = h·w a multiple of 4), W the `Rows` weights: products over
    /// as many images as one binding holds.
    #[allow(clippy::too_many_arguments)]
    fn record_rows(
        &self,
        rec: &mut Recorder<'_>,
        x: &Tensor,
        bw: &BcastWeights,
        bias: Option<&Tensor>,
        res: Option<&Tensor>,
        out: &Tensor,
        cout: usize,
        cin: usize,
        hw: usize,
    ) -> Result<()> {
        let n = x.numel() / (cin * hw);
        let (x_img, o_img) = (cin * hw, cout * hw);
        let max = rec.gpu().max_binding() as usize / 4 - 64;
        let per = (max / x_img.max(o_img)).min(n).min(rec.gpu().limits().max_compute_workgroups_per_dimension as usize);
        if per == 0 {
            return Err(GpuError::BindingTooLarge { op: "conv2d", bytes: (x_img.max(o_img) * 4) as u64, limit: rec.gpu().max_binding() });
        }
        let product = Matmul { act: self.act, ..Matmul::default() };
        let mut n0 = 0;
        while n0 < n {
            let nb = per.min(n - n0);
            let r = Region { a_start: 0, b_start: n0 * x_img, c_start: n0 * o_img, m: cout, k: cin, n: hw, bias_rows: true, bias_start: 0 };
            product.record_batched(rec, &bw.tensor, x, bias, res, out, r, nb, [0, x_img, o_img])?;
            n0 += nb;
        }
        Ok(())
    }

    #[allow(clippy::too_many_arguments)]
    fn record_bcast(
        &self,
        rec: &mut Recorder<'_>,
        x: &Tensor,
        wd: [usize; 4],
        bw: &BcastWeights,
        sw: u32,
        bias: Option<&Tensor>,
        res: Option<&Tensor>,
        out: &Tensor,
        (oh, ow): (usize, usize),
    ) -> Result<()> {
        let xd = dims4("conv2d", "input", x)?;
        let (entry, sw) = match bw.kind {
            BcastKind::K3 => ("k3", sw),
            BcastKind::K7 => ("k7", sw),
            BcastKind::K1 => ("k1", 1),
            BcastKind::Rows => {
                return Err(GpuError::Invalid { op: "conv2d", detail: "1×1 weights laid out for the matrix product".into() })
            }
        };
        let key = KernelKey::new(&BCAST_SHADER, entry).with("RL", bw.rl as u32).with("SW", sw);
        let x_img = xd[1] * xd[2] * xd[3];
        let o_img = wd[0] * oh * ow;
        let max_groups = rec.gpu().limits().max_compute_workgroups_per_dimension as usize;
        let max = rec.gpu().max_binding() as usize / 4 - 64;
        let per = (max / x_img.max(o_img)).min(xd[0]).min(max_groups);
        if per == 0 {
            return Err(GpuError::BindingTooLarge { op: "conv2d", bytes: (x_img.max(o_img) * 4) as u64, limit: rec.gpu().max_binding() });
        }
        let cout_g = wd[0] / self.groups;
        let co_blocks = cout_g.div_ceil(BcastWeights::channels_per_block(bw.kind, bw.rl));
        let lanes_needed = match bw.kind {
            BcastKind::K3 => {
                // A lane's pixels: eight at stride 1 and with one channel group
                // (folded), else four; a dilation apart at stride 1.
                let pstep = if sw == 1 { self.dilation[1] } else { 1 };
                let px = if sw == 1 || bw.rl == 1 { 8 } else { 4 };
                oh * ow.div_ceil(px * pstep) * pstep
            }
            // Eight pixels per lane with two channel groups, else four.
            BcastKind::K7 => oh * ow.div_ceil(if bw.rl == 2 { 8 } else { 4 }),
            BcastKind::K1 | BcastKind::Rows => xd[2] * xd[3] / 4,
        };
        let ws = texel_window(rec, &bw.tensor, 0, bw.tensor.numel()).0;
        let (bb, _) = match bias {
            Some(b) => window(rec, b, 0, b.numel()),
            // A stand-in the kernel skips (the weights live as texels alone).
            None => window(rec, x, 0, 1),
        };
        let geom = ConvGeom::new(xd, wd[0], (oh, ow), (wd[2], wd[3]), self.stride, self.padding, self.dilation, self.groups);
        let mut n0 = 0;
        while n0 < xd[0] {
            let nb = per.min(xd[0] - n0);
            let (xb, x_off) = window(rec, x, n0 * x_img, nb * x_img);
            if bw.kind == BcastKind::K1 && x_off % 4 != 0 {
                return Err(GpuError::Invalid { op: "conv2d", detail: format!("input window at element {x_off}: not whole vec4s") });
            }
            let (ob, out_off) = window(rec, out, n0 * o_img, nb * o_img);
            let (rb, res_off) = match res {
                Some(r) => window(rec, r, n0 * o_img, nb * o_img),
                None => (bb, 0),
            };
            let p = Params {
                geom,
                co_blocks: co_blocks as u32,
                x_off,
                res_off,
                out_off,
                blk0: 0,
                ci0: 0,
                ci1: wd[1] as u32,
                w_base: 0,
                w_stride: bw.stride as u32,
                flags: LAST | epilogue_flags(bias.is_some(), res.is_some(), false, self.act),
            };
            let blocks = (self.groups * co_blocks) as u32;
            let groups = match bw.kind {
                // Channel blocks fastest (see k1 in the shader).
                BcastKind::K1 | BcastKind::Rows => [blocks, div_ceil(lanes_needed, 8), nb as u32],
                _ => [div_ceil(lanes_needed, 8), blocks, nb as u32],
            };
            rec.dispatch(&BCAST_SHADER, &key, &p, &[xb.texels(), ws, bb, rb, ob], groups)?;
            n0 += nb;
        }
        Ok(())
    }
}

/// CPU reference: the definition, summed in the shader's order (input channel,
/// then kernel row, then kernel column).
pub fn conv2d_ref(
    c: &Conv2d,
    x: &ndarray::Array4<f32>,
    w: &ndarray::Array4<f32>,
    bias: Option<&[f32]>,
    res: Option<&ndarray::Array4<f32>>,
) -> ndarray::Array4<f32> {
    let (n, cin, h, wd) = x.dim();
    let (cout, cin_g, kh, kw) = w.dim();
    let (oh, ow) = c.out_hw(h, wd, kh, kw).expect("kernel fits");
    let cout_g = cout / c.groups;
    let mut out = ndarray::Array4::<f32>::zeros((n, cout, oh, ow));
    for b in 0..n {
        for co in 0..cout {
            let g = co / cout_g;
            for oy in 0..oh {
                for ox in 0..ow {
                    let mut acc = 0f32;
                    for ci in 0..cin_g {
                        for ky in 0..kh {
                            for kx in 0..kw {
                                let iy = (oy * c.stride[0] + ky * c.dilation[0]) as isize - c.padding[0] as isize;
                                let ix = (ox * c.stride[1] + kx * c.dilation[1]) as isize - c.padding[1] as isize;
                                if iy >= 0 && ix >= 0 && (iy as usize) < h && (ix as usize) < wd {
                                    acc = w[[co, ci, ky, kx]].mul_add(x[[b, g * cin_g + ci, iy as usize, ix as usize]], acc);
                                }
                            }
                        }
                    }
                    let mut v = acc + bias.map(|bv| bv[co]).unwrap_or(0.0);
                    if let Some(r) = res {
                        v += r[[b, co, oy, ox]];
                    }
                    out[[b, co, oy, ox]] = c.act.apply(v);
                }
            }
        }
    }
    debug_assert_eq!(cin, cin_g * c.groups);
    out
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::gpu::DType;
    use crate::ops::testutil::{assert_close, gpu, rand_vec, tunings};
    use ndarray::Array4;

    fn arr(shape: (usize, usize, usize, usize), seed: u64) -> Array4<f32> {
        Array4::from_shape_vec(shape, rand_vec(shape.0 * shape.1 * shape.2 * shape.3, seed)).unwrap()
    }

    fn run(c: Conv2d, x: (usize, usize, usize, usize), cout: usize, k: (usize, usize), bias: bool, res: bool, seed: u64) {
        for g in tunings() {
            run_on(g, c, x, cout, k, bias, res, seed);
        }
    }

    #[allow(clippy::too_many_arguments)]
    fn run_on(
        g: &crate::gpu::Gpu,
        c: Conv2d,
        x: (usize, usize, usize, usize),
        cout: usize,
        k: (usize, usize),
        bias: bool,
        res: bool,
        seed: u64,
    ) {
        let xa = arr(x, seed);
        let wa = arr((cout, x.1 / c.groups, k.0, k.1), seed + 1);
        let ba = rand_vec(cout, seed + 2);
        let (oh, ow) = c.out_hw(x.2, x.3, k.0, k.1).unwrap();
        let ra = arr((x.0, cout, oh, ow), seed + 3);
        let tx = g.upload(&[x.0, x.1, x.2, x.3], xa.as_slice().unwrap()).unwrap();
        let tw = ConvWeights::upload_for(g, [cout, x.1 / c.groups, k.0, k.1], c.groups, wa.as_slice().unwrap(), Some(&c)).unwrap();
        let tb = g.upload(&[cout], &ba).unwrap();
        let tr = g.upload(&[x.0, cout, oh, ow], ra.as_slice().unwrap()).unwrap();
        let out = g.empty(&[x.0, cout, oh, ow], DType::F32).unwrap();
        let mut rec = g.recorder();
        c.record(&mut rec, &tx, &tw, bias.then_some(&tb), res.then_some(&tr), &out).unwrap();
        rec.submit().unwrap();
        let got = g.read(&out).unwrap();
        let want = conv2d_ref(&c, &xa, &wa, bias.then_some(&ba), res.then_some(&ra));
        // Same summation order as the reference: 1e-5.
        assert_close(&format!("conv2d {c:?} x{x:?} cout {cout} k{k:?} ({:?} tuning)", g.tuning()), &got, want.as_slice().unwrap(), 1e-5);
    }

    #[test]
    fn kernel_sizes_strides_padding() {
        run(Conv2d::new().padding(1), (1, 3, 17, 23), 5, (3, 3), true, false, 1);
        run(Conv2d::new(), (2, 1, 9, 9), 1, (1, 1), false, false, 2);
        // 1×1 over rows of whole vec4s (the pointwise path), one row ending mid-tile.
        run(Conv2d::new().act(Act::Relu), (2, 5, 6, 12), 7, (1, 1), true, true, 11);
        run(Conv2d::new(), (1, 3, 3, 16), 9, (1, 1), true, false, 12);
        // Two blocks of channels (the second a quarter full), a batch, a residual.
        run(Conv2d::new().act(Act::Sigmoid), (2, 9, 4, 10), 40, (1, 1), true, true, 35);
        // Input channels in whole vec4s: the texel matrix product on CPU
        // drivers (partial blocks of rows, a batch, residual and activation;
        // an image that is not whole vec4s goes through padded copies).
        run(Conv2d::new().act(Act::Relu), (2, 8, 6, 12), 7, (1, 1), true, true, 44);
        run(Conv2d::new().act(Act::Sigmoid), (1, 12, 5, 16), 40, (1, 1), true, false, 45);
        run(Conv2d::new(), (3, 16, 3, 44), 72, (1, 1), false, true, 46);
        run(Conv2d::new().act(Act::Relu), (2, 8, 5, 7), 9, (1, 1), true, true, 47);
        run(Conv2d::new().stride(2).padding(3), (1, 3, 31, 29), 9, (7, 7), true, false, 3);
        run(Conv2d::new().stride(4), (1, 6, 16, 24), 7, (4, 4), false, false, 4);
        // Stride-2 row segments: 3 and 7 wide, rows ending mid-tile, a residual;
        // one to four channel groups.
        run(Conv2d::new().stride(2).padding(1).act(Act::Relu), (2, 5, 17, 23), 11, (3, 3), true, true, 19);
        run(Conv2d::new().stride(2).padding(1).act(Act::Relu), (1, 6, 11, 45), 20, (3, 3), true, true, 33);
        run(Conv2d::new().stride(2).padding(1), (1, 3, 9, 27), 6, (3, 3), true, false, 34);
        run(Conv2d::new().stride(2).padding(3), (1, 4, 12, 37), 6, (7, 7), false, true, 20);
        // 7×7 at stride 1 with four channel groups (the broadcast kernel k7 on CPU drivers).
        run(Conv2d::new().padding(3).act(Act::Relu), (1, 5, 11, 19), 40, (7, 7), true, true, 22);
        // Two channel groups, eight pixels per lane: 48 channels in three
        // blocks at stride 2, 12 in one at stride 1, rows ending mid-tile.
        run(Conv2d::new().stride(2).padding(3).act(Act::Relu), (2, 6, 21, 37), 48, (7, 7), true, true, 48);
        run(Conv2d::new().padding(3), (1, 3, 9, 13), 12, (7, 7), true, false, 49);
        run(Conv2d { stride: [2, 1], padding: [0, 2], ..Conv2d::new() }, (1, 4, 11, 13), 3, (3, 5), true, false, 5);
    }

    #[test]
    fn gathered_patches() {
        // Strided 1×1 and kernel = stride take k1 (or the matrix product, for
        // whole vec4s of features) over gathered patches on CPU drivers:
        // batches, a residual, more than one channel group.
        run(Conv2d::new().stride(2), (2, 6, 16, 23), 20, (1, 1), true, true, 23);
        run(Conv2d::new().stride(4).act(Act::Relu), (1, 5, 16, 32), 40, (4, 4), true, false, 24);
        // 2×2 at stride 2 takes k3 (a zero third tap) instead: odd sizes, all
        // four channel groups.
        run(Conv2d::new().stride(2), (2, 3, 8, 12), 9, (2, 2), false, true, 25);
        run(Conv2d::new().stride(2).act(Act::Relu), (1, 20, 9, 15), 40, (2, 2), true, false, 32);
        // Output sizes that are not whole vec4s: padded copies.
        run(Conv2d::new().stride(2).act(Act::Relu), (1, 4, 6, 10), 8, (1, 1), true, true, 26);
        run(Conv2d::new(), (2, 12, 1, 1), 20, (1, 1), true, true, 27);
        run(Conv2d::new().stride(3).act(Act::Sigmoid), (1, 5, 9, 7), 9, (3, 3), false, false, 28);
        // They do take that path: without the general layout they still run.
        let Some(g) = gpu() else { return };
        if !bcast_supported(g) {
            return;
        }
        for (c, x, k) in [
            (Conv2d::new().stride(4), [1, 5, 16, 32], 4),
            (Conv2d::new(), [2, 12, 1, 1], 1),
            (Conv2d::new().stride(2), [1, 4, 6, 10], 1),
            (Conv2d::new().stride(3), [1, 5, 9, 12], 3),
        ] {
            let mut w = ConvWeights::upload_for(g, [8, x[1], k, k], 1, &vec![0.5; 8 * x[1] * k * k], Some(&c)).unwrap();
            w.tensor = None;
            let (oh, ow) = c.out_hw(x[2], x[3], k, k).unwrap();
            let (tx, out) = (g.upload(&x, &vec![1.0; x.iter().product()]).unwrap(), g.empty(&[x[0], 8, oh, ow], DType::F32).unwrap());
            let mut rec = g.recorder();
            c.record(&mut rec, &tx, &w, None, None, &out).unwrap();
            rec.submit().unwrap();
            assert!(g.read(&out).unwrap().iter().all(|&v| v == 0.5 * (x[1] * k * k) as f32), "{c:?} on {x:?}");
        }
    }

    #[test]
    fn dilation_groups_residual_activation() {
        run(Conv2d::new().padding(6).dilation(6).act(Act::Relu), (1, 8, 20, 20), 11, (3, 3), true, false, 6);
        run(Conv2d::new().padding(1).groups(4).act(Act::Sigmoid), (3, 8, 10, 7), 12, (3, 3), true, false, 7);
        run(Conv2d::new().padding(1).groups(5), (1, 5, 9, 9), 5, (3, 3), false, false, 8);
        run(Conv2d::new().padding(1).act(Act::Relu), (2, 13, 12, 15), 17, (3, 3), true, true, 9);
        // Dilated 3-wide rows: lanes take every d-th pixel; widths that end mid-run.
        run(Conv2d::new().padding(2).dilation(2), (1, 4, 9, 21), 9, (3, 3), true, true, 16);
        run(Conv2d { padding: [1, 18], dilation: [1, 18], ..Conv2d::new() }, (1, 3, 5, 45), 8, (3, 3), false, false, 17);
        run(Conv2d { padding: [1, 6], dilation: [1, 6], ..Conv2d::new() }, (1, 3, 4, 100), 8, (3, 3), true, false, 21);
        run(Conv2d { stride: [2, 1], padding: [3, 3], dilation: [3, 3], ..Conv2d::new() }, (1, 2, 13, 30), 5, (3, 3), true, false, 18);
        // Eight pixels per lane (more than one channel group) and four (one):
        // dilated, rows ending mid-tile, a batch.
        run(Conv2d { padding: [1, 2], dilation: [1, 2], ..Conv2d::new() }, (1, 5, 6, 61), 20, (3, 3), true, true, 29);
        run(Conv2d::new().padding(1).act(Act::Relu), (2, 6, 5, 37), 12, (3, 3), true, false, 30);
        run(Conv2d::new().padding(1), (1, 7, 3, 16), 3, (3, 3), false, true, 31);
        // One channel group in folded blocks of four: two groups of three
        // channels, and 2×2 at stride 2 (k3 with a zero tap) with a residual.
        run(Conv2d::new().padding(1).groups(2).act(Act::Relu), (1, 4, 6, 21), 6, (3, 3), true, true, 36);
        run(Conv2d::new().stride(2), (1, 5, 9, 14), 3, (2, 2), true, true, 37);
        // Kernel rows that reach no input for a workgroup's rows are skipped:
        // ASPP-like dilations past the height, and output rows in the padding
        // with no kernel row inside (bias only), in every tile shape.
        run(Conv2d::new().padding(8).dilation(8).act(Act::Relu), (1, 6, 10, 13), 20, (3, 3), true, true, 40);
        run(Conv2d { padding: [4, 1], ..Conv2d::new() }, (1, 5, 3, 11), 3, (3, 3), true, false, 41);
        run(Conv2d { padding: [4, 1], ..Conv2d::new() }, (2, 5, 3, 11), 12, (3, 3), true, true, 42);
        run(Conv2d { stride: [2, 2], padding: [4, 1], ..Conv2d::new() }, (1, 4, 5, 12), 10, (3, 3), true, false, 43);
    }

    #[test]
    fn weights_over_several_windows() {
        // 8 blocks of 40x3x3 weights, 5 per window: two windows.
        run(Conv2d::new().padding(1), (1, 40, 7, 9), 64, (3, 3), true, false, 13);
        // One block larger than a window: input channels in runs that continue
        // from the partial sums; bias, residual and activation on the last run.
        run(Conv2d::new().padding(1).act(Act::Relu), (2, 300, 5, 11), 12, (3, 3), true, true, 14);
        run(Conv2d::new().groups(2), (1, 600, 4, 4), 10, (1, 1), false, false, 15);
    }

    /// Four output channels of one tap share a vec4, two vec4s per tap make a
    /// block of eight; groups pad to eight, blocks to 256 bytes.
    #[test]
    fn packed_layout() {
        // cout 6 in 2 groups (3 per group), cin/groups 1, 1x2 kernel.
        let w: Vec<f32> = (0..12).map(|i| i as f32 + 1.0).collect();
        let p = ConvWeights::pack([6, 1, 1, 2], 2, &w);
        // group 0 (block 0): tap 0 of channels 0, 1, 2 (+ pad), then channels
        // 4..7 of tap 0 (all pad), tap 1 likewise; group 1 one block stride on.
        let mut want = vec![0f32; WINDOW_VEC4 * 4];
        want[..4].copy_from_slice(&[1.0, 3.0, 5.0, 0.0]);
        want[8..12].copy_from_slice(&[2.0, 4.0, 6.0, 0.0]);
        want[64..68].copy_from_slice(&[7.0, 9.0, 11.0, 0.0]);
        want[72..76].copy_from_slice(&[8.0, 10.0, 12.0, 0.0]);
        assert_eq!(p, want);
        // One window holds both blocks.
        assert_eq!(ConvWeights::plan([6, 1, 1, 2], 2), [Window { blk0: 0, blocks: 2, ci0: 0, ci1: 1, start: 0 }]);
        // 300 input channels of 3x3: 5400 vec4s per block, split into runs of 224 channels.
        let plan = ConvWeights::plan([16, 300, 3, 3], 1);
        let runs: Vec<(usize, usize, usize)> = plan.iter().map(|w| (w.blk0, w.ci0, w.ci1)).collect();
        assert_eq!(runs, [(0, 0, 224), (0, 224, 300), (1, 0, 224), (1, 224, 300)]);
        assert!(plan.iter().all(|w| (w.start * 16) % 256 == 0));
    }

    #[test]
    fn cpu_drivers_get_the_broadcast_kernels() {
        // Otherwise every test above would pass on the general kernel alone.
        let Some(g) = gpu() else { return };
        let w = |k: usize| ConvWeights::upload(g, [16, 4, k, k], 1, &vec![0.0; 16 * 4 * k * k]).unwrap();
        let on_lavapipe = g.is_cpu() && g.tuning() == Tuning::Cpu && g.info().name.contains("llvmpipe");
        if on_lavapipe {
            assert!(bcast_supported(g), "lavapipe's subgroups: {}..{}", g.info().subgroup_min_size, g.info().subgroup_max_size);
        }
        for (k, kind) in [(3, BcastKind::K3), (7, BcastKind::K7), (1, BcastKind::Rows)] {
            let got = w(k).bcast.map(|b| (b.kind, b.rl));
            assert_eq!(got, bcast_supported(g).then_some((kind, 2)), "{k}x{k}");
        }
        // 1×1 over input channels that are not whole vec4s: k1.
        let odd = ConvWeights::upload(g, [16, 5, 1, 1], 1, &[0.0; 80]).unwrap();
        assert_eq!(odd.bcast.map(|b| b.kind), bcast_supported(g).then_some(BcastKind::K1));
        assert!(w(5).bcast.is_none());
        let down = ConvWeights::upload_for(g, [16, 4, 2, 2], 1, &[0.0; 256], Some(&Conv2d::new().stride(2))).unwrap();
        assert_eq!(down.bcast.map(|b| b.kind), bcast_supported(g).then_some(BcastKind::K3));
        // Gathered patches: the weights folded to [cout, cin·kh·kw, 1, 1],
        // for the matrix product (64 features) or k1 (27).
        let patch = ConvWeights::upload_for(g, [16, 4, 4, 4], 1, &[0.0; 1024], Some(&Conv2d::new().stride(4))).unwrap();
        assert_eq!(patch.bcast.map(|b| b.kind), bcast_supported(g).then_some(BcastKind::Rows));
        let patch = ConvWeights::upload_for(g, [16, 3, 3, 3], 1, &[0.0; 432], Some(&Conv2d::new().stride(3))).unwrap();
        assert_eq!(patch.bcast.map(|b| b.kind), bcast_supported(g).then_some(BcastKind::K1));
        // Attributes the broadcast kernel always takes keep only its layout;
        // others keep the general one too.
        let only = |c: Conv2d| ConvWeights::upload_for(g, [16, 4, 3, 3], 1, &[0.0; 576], Some(&c)).unwrap().tensor.is_none();
        assert_eq!(only(Conv2d::new().padding(1)), bcast_supported(g));
        assert!(!only(Conv2d::new().stride(3)));
    }

    #[test]
    fn bad_shapes_are_errors() {
        let Some(g) = gpu() else { return };
        let x = g.empty(&[1, 4, 8, 8], DType::F32).unwrap();
        let w = ConvWeights::upload(g, [6, 3, 3, 3], 1, &[0.0; 162]).unwrap();
        let out = g.empty(&[1, 6, 6, 6], DType::F32).unwrap();
        let mut rec = g.recorder();
        let e = Conv2d::new().record(&mut rec, &x, &w, None, None, &out).unwrap_err();
        assert!(e.to_string().contains("input channels"), "{e}");
        let w = ConvWeights::upload(g, [6, 4, 9, 9], 1, &[0.0; 6 * 4 * 81]).unwrap();
        let e = Conv2d::new().record(&mut rec, &x, &w, None, None, &out).unwrap_err();
        assert!(e.to_string().contains("does not fit"), "{e}");
    }
}
