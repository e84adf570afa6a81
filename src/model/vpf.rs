//! VPF, the Voxel Pooling Former: a small ViT over the pooled BEV map, added
//! back as a residual.
//!
//! ```text
//! tokens = patch_embed(bev) + pos_embed             conv k = s = p (a linear layer on the patches); tokens row-major over (y, x)
//! tokens = [x + attn(norm1 x); x + mlp(norm2 x)] × depth      (pre-norm)
//! bev   += unpatchify(proj_out(norm tokens))        feature index c·p² + py·p + px
//! ```

use super::layers::{LayerNorm, Linear, Result};
use super::weights::Weights;
use crate::gpu::{DType, Gpu, Recorder, Tensor};
use crate::ops::copy::{copy_strided, permute, Strided};
use crate::ops::matmul::Matmul;
use crate::ops::softmax::softmax;

struct Block {
    norm1: LayerNorm,
    qkv: Linear,
    proj: Linear,
    norm2: LayerNorm,
    fc1: Linear,
    fc2: Linear,
}

pub struct Vpf {
    patch_embed: Linear,
    pos_embed: Tensor,
    blocks: Vec<Block>,
    norm: LayerNorm,
    proj_out: Linear,
    patch: usize,
    heads: usize,
}

impl Vpf {
    pub fn load(gpu: &Gpu, wt: &Weights) -> Result<Vpf> {
        let p = "backbone.vpf";
        let cfg = &wt.config.vpf;
        let mut blocks = Vec::new();
        for i in 0..cfg.depth {
            let b = format!("{p}.layers.{i}");
            blocks.push(Block {
                norm1: LayerNorm::load(gpu, wt, &format!("{b}.norm1"))?,
                qkv: Linear::load(gpu, wt, &format!("{b}.attn.qkv"))?,
                proj: Linear::load(gpu, wt, &format!("{b}.attn.proj"))?,
                norm2: LayerNorm::load(gpu, wt, &format!("{b}.norm2"))?,
                fc1: Linear::load(gpu, wt, &format!("{b}.mlp.fc1"))?,
                fc2: Linear::load(gpu, wt, &format!("{b}.mlp.fc2"))?,
            });
        }
        let (ps, pe) = wt.host(&format!("{p}.pos_embed"), "weight")?;
        Ok(Vpf {
            patch_embed: Linear::load_patches(gpu, wt, &format!("{p}.patch_embed"))?,
            pos_embed: gpu.upload(&ps[1..], pe)?,
            blocks,
            norm: LayerNorm::load(gpu, wt, &format!("{p}.norm"))?,
            proj_out: Linear::load(gpu, wt, &format!("{p}.proj_out"))?,
            patch: cfg.patch,
            heads: cfg.heads,
        })
    }

    /// `res + attn(x)`, the residual added in the output projection.
    fn attention(&self, rec: &mut Recorder<'_>, b: &Block, x: &Tensor, res: &Tensor) -> Result<Tensor> {
        let (n, d) = (x.dim(0), x.dim(1));
        let (m, dh) = (self.heads, d / self.heads);
        let qkv = b.qkv.forward(rec, x)?;
        // qkv rows are [q | k | v], each heads-major: q and v gathered as
        // [heads, n, dh], k as [heads, dh, n] (Kᵀ, so that the scores are a
        // plain product).
        let part = |rec: &mut Recorder<'_>, i: usize, shape: [usize; 3], strides: Vec<usize>| -> Result<Tensor> {
            let t = rec.gpu().empty(&shape, DType::F32)?;
            copy_strided(rec, &qkv, &Strided { offset: i * d, strides }, &t, &Strided::contiguous(&shape), &shape)?;
            Ok(t)
        };
        let q = part(rec, 0, [m, n, dh], vec![dh, 3 * d, 1])?;
        let kt = part(rec, 1, [m, dh, n], vec![dh, 1, 3 * d])?;
        let v = part(rec, 2, [m, n, dh], vec![dh, 3 * d, 1])?;
        let scores = rec.gpu().empty(&[m, n, n], DType::F32)?;
        Matmul::new().alpha(1.0 / (dh as f32).sqrt()).record(rec, &q, &kt, None, &scores)?;
        let probs = rec.gpu().empty(&[m, n, n], DType::F32)?;
        softmax(rec, &scores, 2, &probs)?;
        let o = rec.gpu().empty(&[m, n, dh], DType::F32)?;
        Matmul::new().record(rec, &probs, &v, None, &o)?;
        let merged = rec.gpu().empty(&[n, m, dh], DType::F32)?;
        permute(rec, &o, &[1, 0, 2], &merged)?;
        b.proj.forward_res(rec, &merged.reshape(&[n, d]).expect("same size"), res)
    }

    pub fn forward(&self, rec: &mut Recorder<'_>, bev: &Tensor) -> Result<Tensor> {
        let s = bev.shape().to_vec();
        let (c, y, x) = (s[1], s[2], s[3]);
        let p = self.patch;
        let (gy, gx) = (y / p, x / p);
        // Patch (ty, tx) as one row of c·p² features (c, py, px): the
        // convolution's sum, in its order, as one matrix product.
        let cols = rec.gpu().empty(&[gy * gx, c * p * p], DType::F32)?;
        let src = Strided { offset: 0, strides: vec![p * x, p, y * x, x, 1] };
        copy_strided(rec, bev, &src, &cols, &Strided::contiguous(&[gy, gx, c, p, p]), &[gy, gx, c, p, p])?;
        // The residuals are added in the products' epilogues where the
        // product's kernel has one (one dispatch for a layer and its residual).
        let mut t = self.patch_embed.forward_res(rec, &cols, &self.pos_embed)?;
        for b in &self.blocks {
            let n = b.norm1.forward(rec, &t)?;
            t = self.attention(rec, b, &n, &t)?;
            let n = b.norm2.forward(rec, &t)?;
            let h = b.fc1.forward(rec, &n)?;
            t = b.fc2.forward_res(rec, &h, &t)?;
        }
        let n = self.norm.forward(rec, &t)?;
        // The map's own patches are the residual: bev + unpatchify(o) is
        // unpatchify(o + patches), with no pass over the map of its own.
        let o = self.proj_out.forward_res(rec, &n, &cols)?;
        // Token (ty, tx) feature c·p² + py·p + px lands at (c, ty·p + py, tx·p + px).
        let img = rec.gpu().empty(&[1, c, y, x], DType::F32)?;
        let src = Strided { offset: 0, strides: vec![p * p, gx * c * p * p, p, c * p * p, 1] };
        copy_strided(rec, &o, &src, &img, &Strided::contiguous(&[c, gy, p, gx, p]), &[c, gy, p, gx, p])?;
        Ok(img)
    }
}
