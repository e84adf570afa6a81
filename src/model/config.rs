//! The architecture config carried in the manifest (every hyper-parameter the
//! reference model was built with). Unknown fields are ignored; missing
//! required ones are an error naming the field.

use serde::Deserialize;

#[derive(Debug, Clone, Deserialize)]
pub struct ImageCfg {
    pub height: usize,
    pub width: usize,
    pub source_height: usize,
    pub source_width: usize,
    pub channel_order: String,
    pub mean: [f32; 3],
    pub std: [f32; 3],
}

#[derive(Debug, Clone, Deserialize)]
pub struct HeightNetCfg {
    pub mid_channels: usize,
    pub context_channels: usize,
    pub num_basic_blocks: usize,
    pub aspp: bool,
    pub dcn: bool,
}

#[derive(Debug, Clone, Deserialize)]
pub struct BinsCfg {
    pub min: f64,
    pub max: f64,
    pub num: usize,
    pub alpha: f64,
}

#[derive(Debug, Clone, Deserialize)]
pub struct VoxelCfg {
    pub x: [f64; 3],
    pub y: [f64; 3],
    pub z: [f64; 3],
}

#[derive(Debug, Clone, Deserialize)]
pub struct DmscCfg {
    pub enabled: bool,
    #[serde(default)]
    pub levels: usize,
    #[serde(default)]
    pub heads: usize,
    #[serde(default)]
    pub points: usize,
    #[serde(default)]
    pub pos_temperature: f64,
}

#[derive(Debug, Clone, Deserialize)]
pub struct VpfCfg {
    pub enabled: bool,
    #[serde(default)]
    pub patch: usize,
    #[serde(default)]
    pub embed_dim: usize,
    #[serde(default)]
    pub depth: usize,
    #[serde(default)]
    pub heads: usize,
}

#[derive(Debug, Clone, Deserialize)]
pub struct HeadCfg {
    pub tasks: Vec<Vec<String>>,
}

#[derive(Debug, Clone, Deserialize)]
pub struct ModelConfig {
    #[serde(default)]
    pub name: String,
    pub image: ImageCfg,
    pub height_net: HeightNetCfg,
    pub downsample: usize,
    pub height_bins: BinsCfg,
    /// The plane the height bins and the ego z = 0 are measured from.
    pub height_reference: crate::camera::HeightReference,
    pub voxel: VoxelCfg,
    pub dmsc: DmscCfg,
    pub vpf: VpfCfg,
    pub head: HeadCfg,
    pub coder: crate::post::Coder,
    pub nms: crate::post::Nms,
}

/// Largest network input side, pixels (8K video).
const MAX_INPUT: usize = 8192;
/// Most height bins and BEV cells per side a manifest may ask for.
const MAX_BINS: usize = 1024;
const MAX_BEV_SIDE: usize = 4096;

impl ModelConfig {
    /// Checks the values the engine needs before any GPU work: one sentence
    /// naming the field, its value and what is allowed.
    pub fn validate(&self) -> Result<(), String> {
        let im = &self.image;
        for (name, v) in [("image.height", im.height), ("image.width", im.width)] {
            if v == 0 || v % 32 != 0 || v > MAX_INPUT {
                return Err(format!("config.{name} = {v}: expected a multiple of 32 in 32..={MAX_INPUT}"));
            }
        }
        for (name, v) in [("image.source_height", im.source_height), ("image.source_width", im.source_width)] {
            if v == 0 || v > 100_000 {
                return Err(format!("config.{name} = {v}: expected pixels in 1..=100000"));
            }
        }
        if im.channel_order != "rgb" && im.channel_order != "bgr" {
            return Err(format!("config.image.channel_order = `{}`: expected `rgb` or `bgr`", im.channel_order));
        }
        if let Some(i) = (0..3).find(|&i| !(im.mean[i].is_finite() && im.std[i].is_finite() && im.std[i] > 0.0)) {
            return Err(format!(
                "config.image: mean {} / std {} of channel {i}: expected a finite mean and a positive std",
                im.mean[i], im.std[i]
            ));
        }
        if self.downsample != 16 {
            return Err(format!("config.downsample = {}: the engine lifts at stride 16", self.downsample));
        }
        let b = &self.height_bins;
        if b.num == 0 || b.num > MAX_BINS {
            return Err(format!("config.height_bins.num = {}: expected 1..={MAX_BINS}", b.num));
        }
        if !(b.min.is_finite() && b.max.is_finite() && b.min < b.max && b.alpha.is_finite() && b.alpha > 0.0) {
            return Err(format!("config.height_bins = [{}, {}], alpha {}: expected finite min < max and alpha > 0", b.min, b.max, b.alpha));
        }
        for (name, r) in [("voxel.x", self.voxel.x), ("voxel.y", self.voxel.y), ("voxel.z", self.voxel.z)] {
            if !(r.iter().all(|v| v.is_finite()) && r[2] > 0.0 && r[1] > r[0]) {
                return Err(format!("config.{name} = {r:?}: expected [low, high, step] with high > low and step > 0"));
            }
            let n = (r[1] - r[0]) / r[2];
            if !(1.0..=MAX_BEV_SIDE as f64).contains(&n) {
                return Err(format!("config.{name} = {r:?}: {n:.0} cells, expected 1..={MAX_BEV_SIDE}"));
            }
        }
        if self.head.tasks.is_empty() || self.head.tasks.iter().any(|t| t.is_empty()) {
            return Err("config.head.tasks: expected one or more tasks, each with a class".into());
        }
        if self.nms.min_radius.len() != self.head.tasks.len() {
            return Err(format!("config.nms.min_radius has {} values for {} tasks", self.nms.min_radius.len(), self.head.tasks.len()));
        }
        let c = &self.coder;
        if !(c.out_size_factor.is_finite() && c.out_size_factor > 0.0 && c.voxel_size.iter().all(|v| v.is_finite() && *v > 0.0)) {
            return Err(format!("config.coder: out_size_factor {} and voxel_size {:?} must be positive", c.out_size_factor, c.voxel_size));
        }
        if c.max_num == 0 || self.nms.post_max_size == 0 {
            return Err("config.coder.max_num and config.nms.post_max_size must be positive".into());
        }
        self.height_reference.validate().map_err(|e| format!("config.{e}"))
    }

    /// Feature map (h, w) at the lift's stride.
    pub fn feature_hw(&self) -> (usize, usize) {
        (self.image.height / self.downsample, self.image.width / self.downsample)
    }
    /// Voxel cells (X, Y, Z), as the reference's integer cast computes them.
    pub fn cells(&self) -> [usize; 3] {
        let n = |r: &[f64; 3]| ((r[1] - r[0]) / r[2]) as usize;
        [n(&self.voxel.x), n(&self.voxel.y), n(&self.voxel.z)]
    }
    /// Class names in global label order (tasks concatenated).
    pub fn class_names(&self) -> Vec<String> {
        self.head.tasks.iter().flatten().cloned().collect()
    }
}
