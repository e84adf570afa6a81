//! `heightformer diff`: the engine on one image with capture on, every stage
//! compared with a reference stage dump (`python -m heightformer_ref.dump`)
//! of the same weights, image and calibration.

use std::path::PathBuf;

use anyhow::{bail, Result};

use super::frames::{load_frame, plan, InputSpec};
use crate::gpu::{Gpu, GpuOptions};
use crate::model::diff::{compare_boxes, compare_stages, judge_boxes_rounding, judge_rounding, render, Dump, StageDiff, Yardstick};
use crate::model::{stages, Detector};

pub struct DiffOptions {
    pub weights: PathBuf,
    /// The image, with its calibration as for `detect`.
    pub input: InputSpec,
    pub reference: PathBuf,
    /// Relative L2 error allowed per stage.
    pub tolerance: f64,
    pub gpu: GpuOptions,
}

/// What a comparison found: one row per stage (boxes last), and the table.
pub struct DiffOutcome {
    pub diffs: Vec<StageDiff>,
    pub table: String,
    pub header: String,
}

impl DiffOutcome {
    pub fn failed(&self) -> usize {
        self.diffs.iter().filter(|d| !d.pass).count()
    }
}

pub fn run(opts: &DiffOptions) -> Result<DiffOutcome> {
    let image = opts.input.paths.first().cloned().unwrap_or_default();
    let frame = match plan(&opts.input)?.into_iter().next().map(|f| f.input) {
        Some(Ok(f)) => f,
        Some(Err(e)) => bail!("{e}"),
        None => bail!("{}: no frame to compare", image.display()),
    };
    let loaded = load_frame(&frame)?;
    let dump = Dump::load(&opts.reference)?;
    let gpu = std::sync::Arc::new(Gpu::new(&opts.gpu)?);
    let mut det = Detector::load(&gpu, &opts.weights)?;
    let out = det.detect_raw(&loaded.image, &loaded.calib, true)?;
    let yardstick = dump.yardstick_path(&opts.reference).map(|p| Yardstick::load(&p).map(|y| (p, y))).transpose()?;
    let mut diffs = compare_stages(&out.captured, &dump, opts.tolerance);
    if let Some((_, want)) = dump.get(stages::BOXES) {
        diffs.push(compare_boxes(&out.detections, want).0);
    }
    if let Some((_, y)) = &yardstick {
        judge_rounding(&mut diffs, &out.captured, &dump, y);
        if let Some(d) = diffs.iter_mut().find(|d| d.name == stages::BOXES) {
            judge_boxes_rounding(d, &out.detections, &dump, y);
        }
    }
    let table = render(&diffs, opts.tolerance);
    let mut header = format!("{} vs {} on {}", opts.weights.display(), opts.reference.display(), gpu.info().name);
    if let Some((p, _)) = &yardstick {
        header += &format!("\nfloat64 yardstick: {}", p.display());
    }
    Ok(DiffOutcome { diffs, table, header })
}
