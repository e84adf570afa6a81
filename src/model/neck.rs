//! SECONDFPN: per level a strided conv (downsampling) or transposed conv
//! (upsampling), BN folded, ReLU; the levels concatenated along channels.

use super::layers::{Resample, Result};
use super::weights::Weights;
use crate::gpu::{DType, Gpu, Recorder, Tensor};
use crate::ops::copy::concat;

pub struct SecondFpn {
    deblocks: Vec<Resample>,
}

impl SecondFpn {
    pub fn load(gpu: &Gpu, wt: &Weights, prefix: &str) -> Result<SecondFpn> {
        let mut deblocks = Vec::new();
        while wt.has(&format!("{prefix}.deblocks.{}.0", deblocks.len())) {
            deblocks.push(Resample::load(gpu, wt, &format!("{prefix}.deblocks.{}.0", deblocks.len()))?);
        }
        Ok(SecondFpn { deblocks })
    }

    pub fn levels(&self) -> usize {
        self.deblocks.len()
    }

    pub fn forward(&self, rec: &mut Recorder<'_>, feats: &[Tensor]) -> Result<Tensor> {
        let outs = self.deblocks.iter().zip(feats).map(|(d, f)| d.forward(rec, f)).collect::<Result<Vec<_>>>()?;
        let s = outs[0].shape();
        let c: usize = outs.iter().map(|t| t.dim(1)).sum();
        let out = rec.gpu().empty(&[s[0], c, s[2], s[3]], DType::F32)?;
        let refs: Vec<&Tensor> = outs.iter().collect();
        concat(rec, &refs, 1, &out)?;
        Ok(out)
    }
}
