//! Layers built from manifest entries: weights on the GPU, attributes from the
//! entry, a forward that records into a [`Recorder`] and returns a new tensor.

use super::weights::Weights;
use super::ModelError;
use crate::gpu::{DType, Gpu, Recorder, Tensor};
use crate::ops::conv::{Conv2d, ConvWeights};
use crate::ops::conv_transpose::ConvTranspose2d;
use crate::ops::copy::{copy_strided, Strided};
use crate::ops::layer_norm::layer_norm;
use crate::ops::matmul::{Matmul, Region};
use crate::ops::patches;
use crate::ops::winograd::{self, SharedWinograd};
use crate::ops::Act;

pub type Result<T> = std::result::Result<T, ModelError>;

/// `a + b` into a new tensor (residual adds of the attention blocks).
pub fn add(rec: &mut Recorder<'_>, a: &Tensor, b: &Tensor) -> Result<Tensor> {
    let y = rec.gpu().empty(a.shape(), DType::F32)?;
    crate::ops::elementwise::binary(rec, crate::ops::elementwise::Binary::Add, a, b, &y, Act::None)?;
    Ok(y)
}

/// An entry's bias on the GPU, if it has one.
fn bias(gpu: &Gpu, wt: &Weights, name: &str) -> Result<Option<Tensor>> {
    if wt.has_tensor(name, "bias") {
        Ok(Some(wt.upload(gpu, name, "bias")?))
    } else {
        Ok(None)
    }
}

/// A `conv2d` entry (BatchNorm already folded in by the exporter).
pub struct Conv {
    pub name: String,
    w: ConvWeights,
    b: Option<Tensor>,
    pub spec: Conv2d,
    pub cout: usize,
    kernel: [usize; 2],
}

impl Conv {
    pub fn load(gpu: &Gpu, wt: &Weights, name: &str) -> Result<Conv> {
        let (spec, dims, w) = Self::host(wt, name)?;
        let b = bias(gpu, wt, name)?;
        let w = ConvWeights::upload_for(gpu, dims, spec.groups, w, Some(&spec))
            .map_err(|e| ModelError::Layer { layer: name.into(), detail: e.to_string() })?;
        Ok(Conv { name: name.into(), cout: dims[0], kernel: [dims[2], dims[3]], w, b, spec })
    }

    /// The entry's attributes, weight shape and weights, on the host.
    fn host<'w>(wt: &'w Weights, name: &str) -> Result<(Conv2d, [usize; 4], &'w [f32])> {
        let l = wt.layer(name)?;
        l.expect_op("conv2d")?;
        let spec = Conv2d {
            stride: l.pair("stride")?,
            padding: l.pair("padding")?,
            dilation: l.pair("dilation")?,
            groups: l.int("groups")?,
            act: l.act()?,
        };
        let (shape, w) = wt.host(name, "weight")?;
        Ok((spec, [shape[0], shape[1], shape[2], shape[3]], w))
    }

    /// Overrides the activation (a block's last conv applies ReLU after its residual add).
    pub fn with_act(mut self, act: Act) -> Self {
        self.spec.act = act;
        self
    }

    pub fn out_shape(&self, x: &Tensor) -> Result<[usize; 4]> {
        let s = x.shape();
        let (oh, ow) = self
            .spec
            .out_hw(s[2], s[3], self.kernel[0], self.kernel[1])
            .ok_or_else(|| ModelError::Layer { layer: self.name.clone(), detail: format!("kernel does not fit input {s:?}") })?;
        Ok([s[0], self.cout, oh, ow])
    }

    pub fn forward(&self, rec: &mut Recorder<'_>, x: &Tensor, res: Option<&Tensor>) -> Result<Tensor> {
        let out = rec.gpu().empty(&self.out_shape(x)?, DType::F32)?;
        self.spec.record(rec, x, &self.w, self.b.as_ref(), res, &out).map_err(|e| self.err(e))?;
        rec.mark_layer(&self.name);
        Ok(out)
    }

    fn err(&self, e: crate::gpu::GpuError) -> ModelError {
        ModelError::Layer { layer: self.name.clone(), detail: e.to_string() }
    }
}

/// 3×3 `conv2d` entries that read the same input (the CenterPoint head's
/// first layer of every output). Where the device runs them as Winograd
/// together they share its input transform and product (one
/// [`SharedWinograd`]), each with its own output transform.
pub struct ConvFan {
    names: Vec<String>,
    padding: [usize; 2],
    outs: Vec<(usize, Option<Tensor>, Act)>,
    w: SharedWinograd,
}

impl ConvFan {
    /// None unless every entry is a 3×3 convolution at stride 1 with the
    /// same input channels and padding, and the device takes Winograd for
    /// their output channels together.
    pub fn load(gpu: &Gpu, wt: &Weights, names: &[String]) -> Result<Option<ConvFan>> {
        let mut convs = Vec::new();
        for name in names {
            convs.push(Conv::host(wt, name)?);
        }
        let Some(((first, dims0, _), _)) = convs.split_first() else { return Ok(None) };
        // Same input channels and kernel, same attributes but the activation.
        let same = convs.iter().all(|(s, d, _)| d[1..] == dims0[1..] && Conv2d { act: first.act, ..*s } == *first);
        let total: usize = convs.iter().map(|(_, d, _)| d[0]).sum();
        if !(same && dims0[2..] == [3, 3] && winograd::takes_channels(gpu, dims0[1], total, first)) {
            return Ok(None);
        }
        let weights: Vec<(usize, &[f32])> = convs.iter().map(|(_, d, w)| (d[0], *w)).collect();
        let w = SharedWinograd::upload(gpu, dims0[1], &weights)
            .map_err(|e| ModelError::Layer { layer: names[0].clone(), detail: e.to_string() })?;
        let mut outs = Vec::new();
        for (name, (spec, dims, _)) in names.iter().zip(&convs) {
            let b = bias(gpu, wt, name)?;
            outs.push((dims[0], b, spec.act));
        }
        Ok(Some(ConvFan { names: names.to_vec(), padding: first.padding, outs, w }))
    }

    /// Every entry's output, in the order of the names.
    pub fn forward(&self, rec: &mut Recorder<'_>, x: &Tensor) -> Result<Vec<Tensor>> {
        let s = x.shape();
        let spec = Conv2d { padding: self.padding, ..Conv2d::default() };
        let err = |detail: String| ModelError::Layer { layer: self.names[0].clone(), detail };
        let (oh, ow) = spec.out_hw(s[2], s[3], 3, 3).ok_or_else(|| err(format!("kernel does not fit input {s:?}")))?;
        let mut ys = Vec::new();
        for (cout, _, _) in &self.outs {
            ys.push(rec.gpu().empty(&[s[0], *cout, oh, ow], DType::F32)?);
        }
        let outs: Vec<_> = self.outs.iter().zip(&ys).map(|((_, b, act), y)| (b.as_ref(), *act, y)).collect();
        self.w.record(rec, x, self.padding, &outs).map_err(|e| err(e.to_string()))?;
        for name in &self.names {
            rec.mark_layer(name);
        }
        Ok(ys)
    }
}

/// A `conv_transpose2d` entry.
pub struct ConvT {
    name: String,
    w: Tensor,
    b: Option<Tensor>,
    spec: ConvTranspose2d,
    cout: usize,
    kernel: [usize; 2],
    /// For kernel = stride, no padding, one group (SECONDFPN's upsampling):
    /// the weights as a [cout·kh·kw, cin] matrix and the bias per row, so the
    /// layer is one matrix product and a pixel shuffle.
    gemm: Option<(Tensor, Option<Tensor>)>,
}

impl ConvT {
    pub fn load(gpu: &Gpu, wt: &Weights, name: &str) -> Result<ConvT> {
        let l = wt.layer(name)?;
        l.expect_op("conv_transpose2d")?;
        let spec = ConvTranspose2d {
            stride: l.pair("stride")?,
            padding: l.pair("padding")?,
            output_padding: l.pair("output_padding")?,
            dilation: l.pair("dilation")?,
            groups: l.int("groups")?,
            act: l.act()?,
        };
        let (shape, w) = wt.host(name, "weight")?;
        let (cin, cout_g, kh, kw) = (shape[0], shape[1], shape[2], shape[3]);
        let b = bias(gpu, wt, name)?;
        let shuffle = spec.stride == [kh, kw]
            && spec.padding == [0, 0]
            && spec.output_padding == [0, 0]
            && spec.dilation == [1, 1]
            && spec.groups == 1;
        let gemm = if shuffle {
            let rows = cout_g * kh * kw;
            let mut a = vec![0f32; rows * cin];
            for ci in 0..cin {
                for r in 0..rows {
                    a[r * cin + ci] = w[ci * rows + r];
                }
            }
            let bias = match wt.has_tensor(name, "bias") {
                true => {
                    let (_, bv) = wt.host(name, "bias")?;
                    let rep: Vec<f32> = (0..rows).map(|r| bv[r / (kh * kw)]).collect();
                    Some(gpu.upload(&[rows], &rep)?)
                }
                false => None,
            };
            Some((gpu.upload_constant(&[rows, cin], &a)?, bias))
        } else {
            None
        };
        Ok(ConvT { name: name.into(), cout: cout_g * spec.groups, kernel: [kh, kw], w: wt.upload(gpu, name, "weight")?, b, spec, gemm })
    }

    pub fn forward(&self, rec: &mut Recorder<'_>, x: &Tensor) -> Result<Tensor> {
        let s = x.shape();
        let (oh, ow) = self
            .spec
            .out_hw(s[2], s[3], self.kernel[0], self.kernel[1])
            .ok_or_else(|| ModelError::Layer { layer: self.name.clone(), detail: format!("does not fit input {s:?}") })?;
        let out = rec.gpu().empty(&[s[0], self.cout, oh, ow], DType::F32)?;
        let err = |e: crate::gpu::GpuError| ModelError::Layer { layer: self.name.clone(), detail: e.to_string() };
        match &self.gemm {
            Some((a, bias)) if s[0] == 1 => {
                let [kh, kw] = self.kernel;
                let (h, w, hw) = (s[2], s[3], s[2] * s[3]);
                let rows = self.cout * kh * kw;
                let cols = rec.gpu().empty(&[rows, hw], DType::F32)?;
                let r = Region { a_start: 0, b_start: 0, c_start: 0, m: rows, k: s[1], n: hw, bias_rows: true, bias_start: 0 };
                Matmul::new().act(self.spec.act).record_region(rec, a, x, bias.as_ref(), &cols, r).map_err(err)?;
                // cols[(co, ky, kx), (iy, ix)] → out[co, iy·kh + ky, ix·kw + kx]
                if patches::shuffle_fits(rec.gpu(), self.kernel, (h, w), self.cout) {
                    patches::shuffle(rec, &cols, self.kernel, (h, w), &out).map_err(err)?;
                } else {
                    let src = Strided { offset: 0, strides: vec![kh * kw * hw, w, kw * hw, 1, hw] };
                    copy_strided(rec, &cols, &src, &out, &Strided::contiguous(&[self.cout, h, kh, w, kw]), &[self.cout, h, kh, w, kw])
                        .map_err(err)?;
                }
            }
            _ => self.spec.record(rec, x, &self.w, self.b.as_ref(), None, &out).map_err(err)?,
        }
        Ok(out)
    }
}

/// Either sampling direction of a SECONDFPN level.
pub enum Resample {
    Down(Conv),
    Up(ConvT),
}

impl Resample {
    pub fn load(gpu: &Gpu, wt: &Weights, name: &str) -> Result<Resample> {
        Ok(match wt.layer(name)?.op.as_str() {
            "conv_transpose2d" => Resample::Up(ConvT::load(gpu, wt, name)?),
            _ => Resample::Down(Conv::load(gpu, wt, name)?),
        })
    }
    pub fn forward(&self, rec: &mut Recorder<'_>, x: &Tensor) -> Result<Tensor> {
        match self {
            Resample::Down(c) => c.forward(rec, x, None),
            Resample::Up(c) => c.forward(rec, x),
        }
    }
}

/// A `linear` entry, applied to the rows of a [rows, in] tensor. The weight is
/// stored transposed ([in, out]) so the product streams contiguous columns.
pub struct Linear {
    name: String,
    w_t: Tensor,
    b: Tensor,
    pub act: Act,
    pub out_features: usize,
}

/// Host weight [out, in] transposed to [in, out].
fn transpose(out_f: usize, in_f: usize, w: &[f32]) -> Vec<f32> {
    let mut t = vec![0f32; w.len()];
    for o in 0..out_f {
        for i in 0..in_f {
            t[i * out_f + o] = w[o * in_f + i];
        }
    }
    t
}

impl Linear {
    pub fn load(gpu: &Gpu, wt: &Weights, name: &str) -> Result<Linear> {
        Self::load_scaled(gpu, wt, name, None)
    }

    /// A `conv2d` entry whose kernel equals its stride (a patch embedding),
    /// as the linear layer it is on the patches: input features in the
    /// weight's own order (channel, kernel row, kernel column).
    pub fn load_patches(gpu: &Gpu, wt: &Weights, name: &str) -> Result<Linear> {
        let l = wt.layer(name)?;
        l.expect_op("conv2d")?;
        let (kernel, stride, padding) = (l.pair("kernel")?, l.pair("stride")?, l.pair("padding")?);
        if kernel != stride || padding != [0, 0] || l.pair("dilation")? != [1, 1] || l.int("groups")? != 1 {
            return Err(ModelError::Layer {
                layer: name.into(),
                detail: format!("a patch embedding needs kernel = stride, no padding, dilation or groups; got kernel {kernel:?}, stride {stride:?}, padding {padding:?}"),
            });
        }
        let (s, w) = wt.host(name, "weight")?;
        let (out_f, in_f) = (s[0], s[1] * s[2] * s[3]);
        let (_, b) = wt.host(name, "bias")?;
        Ok(Linear {
            name: name.into(),
            w_t: gpu.upload_constant(&[in_f, out_f], &transpose(out_f, in_f, w))?,
            b: gpu.upload(&[out_f], b)?,
            act: l.act()?,
            out_features: out_f,
        })
    }

    /// Loads with every output column `j` multiplied by `scale[j]` (weights and
    /// bias), folding a per-output rescale into the layer.
    pub fn load_scaled(gpu: &Gpu, wt: &Weights, name: &str, scale: Option<&[f32]>) -> Result<Linear> {
        let l = wt.layer(name)?;
        l.expect_op("linear")?;
        let (s, w) = wt.host(name, "weight")?;
        let (out_f, in_f) = (s[0], s[1]);
        let (_, b) = wt.host(name, "bias")?;
        let mut w = w.to_vec();
        let mut b = b.to_vec();
        if let Some(sc) = scale {
            for o in 0..out_f {
                for i in 0..in_f {
                    w[o * in_f + i] *= sc[o];
                }
                b[o] *= sc[o];
            }
        }
        Ok(Linear {
            name: name.into(),
            w_t: gpu.upload_constant(&[in_f, out_f], &transpose(out_f, in_f, &w))?,
            b: gpu.upload(&[out_f], &b)?,
            act: l.act()?,
            out_features: out_f,
        })
    }

    pub fn forward(&self, rec: &mut Recorder<'_>, x: &Tensor) -> Result<Tensor> {
        self.run(rec, x, None)
    }

    /// `act(x·W + b + res)`: the layer with a residual connection, added
    /// before the activation and, where the product's kernel can, in the
    /// layer's own dispatch.
    pub fn forward_res(&self, rec: &mut Recorder<'_>, x: &Tensor, res: &Tensor) -> Result<Tensor> {
        self.run(rec, x, Some(res))
    }

    fn run(&self, rec: &mut Recorder<'_>, x: &Tensor, res: Option<&Tensor>) -> Result<Tensor> {
        let rows = x.numel() / x.dim(-1);
        let out = rec.gpu().empty(&[rows, self.out_features], DType::F32)?;
        let x2 = x.reshape(&[rows, x.dim(-1)]).expect("same size");
        let mm = Matmul::new().act(self.act);
        match res {
            Some(res) => mm.record_res(rec, &x2, &self.w_t, Some(&self.b), res, &out),
            None => mm.record(rec, &x2, &self.w_t, Some(&self.b), &out),
        }
        .map_err(|e| ModelError::Layer { layer: self.name.clone(), detail: e.to_string() })?;
        Ok(out)
    }
}

/// A `layer_norm` entry over the last dimension.
pub struct LayerNorm {
    name: String,
    g: Tensor,
    b: Tensor,
    eps: f32,
}

impl LayerNorm {
    pub fn load(gpu: &Gpu, wt: &Weights, name: &str) -> Result<LayerNorm> {
        let l = wt.layer(name)?;
        l.expect_op("layer_norm")?;
        Ok(LayerNorm {
            name: name.into(),
            g: wt.upload(gpu, name, "weight")?,
            b: wt.upload(gpu, name, "bias")?,
            eps: l.float("eps")? as f32,
        })
    }

    pub fn forward(&self, rec: &mut Recorder<'_>, x: &Tensor) -> Result<Tensor> {
        let out = rec.gpu().empty(x.shape(), DType::F32)?;
        layer_norm(rec, x, &self.g, &self.b, self.eps, &out)
            .map_err(|e| ModelError::Layer { layer: self.name.clone(), detail: e.to_string() })?;
        Ok(out)
    }
}

/// Host-side dense layer for the camera branch (a handful of values per
/// camera, computed once).
pub struct HostLinear {
    w: Vec<f32>,
    b: Vec<f32>,
    in_f: usize,
    out_f: usize,
    act: Act,
}

impl HostLinear {
    /// From a `linear` entry, or a 1×1 `conv2d` applied to a 1×1 map.
    pub fn load(wt: &Weights, name: &str) -> Result<HostLinear> {
        let l = wt.layer(name)?;
        let (s, w) = wt.host(name, "weight")?;
        let in_f: usize = s[1..].iter().product();
        let b = if wt.has_tensor(name, "bias") { wt.host(name, "bias")?.1.to_vec() } else { vec![0.0; s[0]] };
        Ok(HostLinear { w: w.to_vec(), b, in_f, out_f: s[0], act: l.act()? })
    }

    /// y = act(W x + b), accumulated in input order as PyTorch's CPU kernels do
    /// for short vectors.
    pub fn apply(&self, x: &[f32]) -> Vec<f32> {
        (0..self.out_f)
            .map(|o| {
                let row = &self.w[o * self.in_f..(o + 1) * self.in_f];
                let acc = row.iter().zip(x).fold(0f32, |acc, (w, v)| acc + w * v);
                self.act.apply(acc + self.b[o])
            })
            .collect()
    }
}
