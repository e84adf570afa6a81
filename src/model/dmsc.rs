//! DMSC: deformable multi-scale spatial cross-attention of the context over
//! the height features — one post-norm Deformable-DETR encoder layer.
//!
//! ```text
//! q = ctx + pos                    reference = own pixel centre, normalised
//! values: value_input_proj(height_feat), then 2×2 average pools per level
//! a = output_proj(sample(value_proj(values), q → offsets, q → softmax weights))
//! x = norm1(ctx + a);  out = norm2(x + linear2(relu(linear1(x))))
//! ```

use super::layers::{add, Conv, LayerNorm, Linear, Result};
use super::weights::Weights;
use crate::gpu::{DType, Gpu, Recorder, Tensor};
use crate::ops::copy::{copy_strided, permute, Strided};
use crate::ops::ms_deform_attn::ms_deform_attn;
use crate::ops::pool::Pool2d;
use crate::ops::softmax::softmax;

/// DETR's normalised sine encoding with Deformable-DETR's half-pixel offset,
/// as [h·w, channels]: the first half of the channels encodes y, the second
/// x; within a half, channel 2k is sin(p / T^(2k/half)) and 2k+1 its cos,
/// with p = (i + 0.5) / (n + 1e-6) · 2π.
pub fn sine_position_encoding(channels: usize, h: usize, w: usize, temperature: f64) -> Vec<f32> {
    let nf = channels / 2;
    let scale = 2.0 * std::f32::consts::PI;
    let dim_t: Vec<f32> = (0..nf).map(|k| (temperature as f32).powf(2.0 * (k / 2) as f32 / nf as f32)).collect();
    let enc = |i: usize, n: usize| -> Vec<f32> {
        let p = (i as f32 + 0.5) / (n as f32 + 1e-6) * scale;
        (0..nf).map(|k| if k % 2 == 0 { (p / dim_t[k]).sin() } else { (p / dim_t[k]).cos() }).collect()
    };
    let mut out = Vec::with_capacity(h * w * channels);
    for i in 0..h {
        let py = enc(i, h);
        for j in 0..w {
            out.extend_from_slice(&py);
            out.extend_from_slice(&enc(j, w));
        }
    }
    out
}

pub struct Dmsc {
    value_input_proj: Conv,
    sampling_offsets: Linear,
    attention_weights: Linear,
    value_proj: Linear,
    output_proj: Linear,
    norm1: LayerNorm,
    linear1: Linear,
    linear2: Linear,
    norm2: LayerNorm,
    heads: usize,
    points: usize,
    levels: Vec<(usize, usize)>,
    /// [h·w, C] sine encoding.
    pos: Tensor,
    /// Reference points repeated over heads, levels and points: [h·w, M·L·P·2].
    reference: Tensor,
}

impl Dmsc {
    pub fn load(gpu: &Gpu, wt: &Weights) -> Result<Dmsc> {
        let p = "backbone.dmsc";
        let cfg = &wt.config.dmsc;
        let (h, w) = wt.config.feature_hw();
        let c = wt.config.height_net.context_channels;
        let (m, l, np) = (cfg.heads, cfg.levels, cfg.points);
        let mut levels = vec![(h, w)];
        for _ in 1..l {
            let (a, b) = *levels.last().unwrap();
            levels.push((a / 2, b / 2));
        }
        // loc = ref + offset / (W_l, H_l): the division is folded into the
        // offset layer's columns, ordered (head, level, point, xy).
        let mut scale = Vec::with_capacity(m * l * np * 2);
        for _ in 0..m {
            for &(lh, lw) in &levels {
                for _ in 0..np {
                    scale.push(1.0 / lw as f32);
                    scale.push(1.0 / lh as f32);
                }
            }
        }
        let mut reference = Vec::with_capacity(h * w * scale.len());
        for i in 0..h {
            for j in 0..w {
                let (rx, ry) = ((j as f32 + 0.5) / w as f32, (i as f32 + 0.5) / h as f32);
                for _ in 0..m * l * np {
                    reference.push(rx);
                    reference.push(ry);
                }
            }
        }
        let lin = |n: &str| Linear::load(gpu, wt, &format!("{p}.{n}"));
        Ok(Dmsc {
            value_input_proj: Conv::load(gpu, wt, &format!("{p}.value_input_proj"))?,
            sampling_offsets: Linear::load_scaled(gpu, wt, &format!("{p}.attn.sampling_offsets"), Some(&scale))?,
            attention_weights: lin("attn.attention_weights")?,
            value_proj: lin("attn.value_proj")?,
            output_proj: lin("attn.output_proj")?,
            norm1: LayerNorm::load(gpu, wt, &format!("{p}.norm1"))?,
            linear1: lin("linear1")?,
            linear2: lin("linear2")?,
            norm2: LayerNorm::load(gpu, wt, &format!("{p}.norm2"))?,
            heads: m,
            points: np,
            pos: gpu.upload(&[h * w, c], &sine_position_encoding(c, h, w, cfg.pos_temperature))?,
            reference: gpu.upload(&[h * w, m * l * np * 2], &reference)?,
            levels,
        })
    }

    /// [1, C, h, w] → [h·w, C]
    fn tokens(rec: &mut Recorder<'_>, x: &Tensor) -> Result<Tensor> {
        let s = x.shape();
        let t = rec.gpu().empty(&[s[2], s[3], s[1]], DType::F32)?;
        permute(rec, &x.reshape(&[s[1], s[2], s[3]]).expect("batch 1"), &[1, 2, 0], &t)?;
        Ok(t.reshape(&[s[2] * s[3], s[1]]).expect("same size"))
    }

    pub fn forward(&self, rec: &mut Recorder<'_>, context: &Tensor, height_feat: &Tensor) -> Result<Tensor> {
        let s = context.shape().to_vec();
        let (c, q) = (s[1], s[2] * s[3]);
        let src = Self::tokens(rec, context)?;
        let query = add(rec, &src, &self.pos)?;

        // Value levels, stacked row-wise, then one projection over all rows.
        let rows: usize = self.levels.iter().map(|(a, b)| a * b).sum();
        let stacked = rec.gpu().empty(&[rows, c], DType::F32)?;
        let mut v = self.value_input_proj.forward(rec, height_feat, None)?;
        let mut at = 0;
        for (i, &(lh, lw)) in self.levels.iter().enumerate() {
            if i > 0 {
                let pooled = rec.gpu().empty(&[1, c, lh, lw], DType::F32)?;
                Pool2d::avg(2, 2, 0).record(rec, &v, &pooled)?;
                v = pooled;
            }
            let t = Self::tokens(rec, &v)?;
            let whole = Strided::contiguous(&[lh * lw, c]);
            copy_strided(rec, &t, &whole, &stacked, &Strided { offset: at * c, strides: whole.strides.clone() }, &[lh * lw, c])?;
            at += lh * lw;
        }
        let value = self.value_proj.forward(rec, &stacked)?;
        let (m, l, p) = (self.heads, self.levels.len(), self.points);
        let dh = c / m;

        let loc = self.sampling_offsets.forward_res(rec, &query, &self.reference)?;
        let logits = self.attention_weights.forward(rec, &query)?;
        let attn = rec.gpu().empty(&[q * m, l * p], DType::F32)?;
        softmax(rec, &logits.reshape(&[q * m, l * p]).expect("same size"), 1, &attn)?;

        let sampled = rec.gpu().empty(&[1, q, m, dh], DType::F32)?;
        ms_deform_attn(
            rec,
            &value.reshape(&[1, rows, m, dh]).expect("same size"),
            &self.levels,
            &loc.reshape(&[1, q, m, l, p, 2]).expect("same size"),
            &attn.reshape(&[1, q, m, l, p]).expect("same size"),
            &sampled,
        )?;
        let r = self.output_proj.forward_res(rec, &sampled.reshape(&[q, c]).expect("same size"), &src)?;
        let x = self.norm1.forward(rec, &r)?;
        let f = self.linear1.forward(rec, &x)?;
        let r = self.linear2.forward_res(rec, &f, &x)?;
        let y = self.norm2.forward(rec, &r)?;
        let out = rec.gpu().empty(&[1, c, s[2], s[3]], DType::F32)?;
        permute(rec, &y, &[1, 0], &out.reshape(&[c, q]).expect("same size"))?;
        Ok(out)
    }
}
