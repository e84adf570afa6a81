//! `heightformer diff`: the engine on one image with capture on, every stage
//! compared with a reference stage dump (`python -m heightformer_ref.dump`)
//! of the same weights, image and calibration; or the onnxruntime backend
//! against the dump (head outputs and boxes), or the two backends against
//! each other.

use std::path::PathBuf;

use anyhow::{bail, Result};

use super::frames::{load_frame, plan, InputSpec};
use crate::gpu::{Gpu, GpuOptions};
use crate::model::diff::{compare_boxes, compare_stages, judge_boxes_rounding, judge_rounding, render, Dump, StageDiff, Yardstick};
use crate::model::{stages, Backend, Detector};

/// What the run is compared with.
pub enum DiffReference {
    /// A reference dump, against the given backend's run.
    Dump { path: PathBuf, backend: Backend },
    /// The engine against onnxruntime on the same frame.
    OnnxRuntime,
}

pub struct DiffOptions {
    pub weights: PathBuf,
    /// The image, with its calibration as for `detect`.
    pub input: InputSpec,
    pub reference: DiffReference,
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
    let engine = |opts: &DiffOptions| -> Result<Detector> {
        let gpu = std::sync::Arc::new(Gpu::new(&opts.gpu)?);
        Ok(Detector::load(&gpu, &opts.weights)?)
    };
    let (mut det, dump, dump_path) = match &opts.reference {
        DiffReference::Dump { path, backend } => {
            let mut dump = Dump::load(path)?;
            let det = match backend {
                Backend::Engine => engine(opts)?,
                Backend::OnnxRuntime => {
                    // onnxruntime computes the graph in one piece: only its outputs can be compared.
                    dump.tensors.retain(|t| t.0.starts_with("head.") || t.0 == stages::BOXES);
                    super::onnxruntime_detector(&opts.weights)?
                }
            };
            (det, dump, Some(path.clone()))
        }
        DiffReference::OnnxRuntime => {
            let mut ort = super::onnxruntime_detector(&opts.weights)?;
            let run = ort.detect_raw(&loaded.image, &loaded.calib, true)?;
            let dump = Dump { tensors: run.captured.tensors, meta: serde_json::Value::Null };
            (engine(opts)?, dump, None)
        }
    };
    let out = det.detect_raw(&loaded.image, &loaded.calib, true)?;
    let yardstick = match &dump_path {
        Some(p) => dump.yardstick_path(p).map(|y| Yardstick::load(&y).map(|t| (y, t))).transpose()?,
        None => None,
    };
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
    let against = match &dump_path {
        Some(p) => p.display().to_string(),
        None => "onnxruntime".to_string(),
    };
    let mut header = format!("{} vs {against}, {}", opts.weights.display(), det.describe());
    if let Some((p, _)) = &yardstick {
        header += &format!("\nfloat64 yardstick: {}", p.display());
    }
    Ok(DiffOutcome { diffs, table, header })
}
