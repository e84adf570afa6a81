//! `heightformer draw`: ground-truth boxes of a dataset drawn on its images
//! and in bird's-eye view, for checking a dataset and its calibration.

use std::path::{Path, PathBuf};

use anyhow::{Context, Result};

use super::frames::{load_frame, plan, FrameInput, InputSpec};
use super::logging::Progress;
use super::picture::{bird_eye_view, boxes_on_image};
use super::FrameFailure;
use crate::io::ground_truth_for_drawing;

pub struct DrawOptions {
    pub inputs: InputSpec,
    pub out: PathBuf,
    pub quiet: bool,
}

#[derive(Debug, Clone, serde::Serialize)]
pub struct DrawSummary {
    pub frames: usize,
    pub pictures: usize,
    pub failures: Vec<FrameFailure>,
}

/// Output folder of a group (`out/` or `out/<group>/`) and its sub-folder.
pub(crate) fn out_dir(out: &Path, group: &str, sub: &str) -> PathBuf {
    if group.is_empty() {
        out.join(sub)
    } else {
        out.join(group).join(sub)
    }
}

pub(crate) fn create_dir(dir: &Path) -> Result<()> {
    std::fs::create_dir_all(dir).with_context(|| format!("{}: cannot create output folder", dir.display()))
}

/// Draws every frame; bad frames are logged, listed and skipped.
pub fn run(opts: &DrawOptions) -> Result<DrawSummary> {
    let mut spec = opts.inputs.clone();
    spec.need_labels = true;
    let planned = plan(&spec)?;
    let mut groups: Vec<&str> = planned.iter().map(|p| p.group.as_str()).collect();
    groups.dedup();
    for g in groups {
        create_dir(&out_dir(&opts.out, g, "vis"))?;
        create_dir(&out_dir(&opts.out, g, "bev"))?;
    }
    let mut progress = Progress::new(planned.len(), opts.quiet);
    let mut summary = DrawSummary { frames: planned.len(), pictures: 0, failures: Vec::new() };
    for p in &planned {
        let label = p.label();
        let result = match &p.input {
            Ok(f) => draw_frame(f, &opts.out, &p.group),
            Err(e) => Err(anyhow::anyhow!("{e}")),
        };
        match result {
            Ok(n) => {
                summary.pictures += 2;
                log::debug!("{label}: {n} boxes drawn");
            }
            Err(e) => {
                log::error!("{label}: {e:#}");
                summary.failures.push(FrameFailure { frame: label.clone(), error: format!("{e:#}") });
            }
        }
        progress.tick(&label);
    }
    progress.finish();
    Ok(summary)
}

fn draw_frame(f: &FrameInput, out: &Path, group: &str) -> Result<usize> {
    let lf = load_frame(f)?;
    let objects = ground_truth_for_drawing(f.kind(), f.label_file()?, &lf.calib, lf.image.dimensions(), lf.scale)?;
    let title = format!("{} GT", f.id);
    boxes_on_image(&lf.image, &lf.calib, &objects, true, &title).save_png(&out_dir(out, group, "vis").join(format!("{}.png", f.id)))?;
    bird_eye_view(&lf.calib, &objects, lf.image.width(), &title).save_png(&out_dir(out, group, "bev").join(format!("{}.png", f.id)))?;
    Ok(objects.iter().filter(|o| o.has_box()).count())
}
