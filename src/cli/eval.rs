//! `heightformer eval`: predictions against a dataset's ground truth,
//! DAIR-V2X-I AP|R40 or Rope3D AP|R40 with the Rope score.
//!
//! Predictions are read per ground-truth frame from `PRED/label_2/{id}.txt`
//! or `PRED/{id}.txt` (KITTI lines with a 16th score column, camera frame),
//! else from `PRED/label_json/{id}.json` or `PRED/{id}.json` (DAIR-V2X-I
//! objects with a `score`, in the frame's ego frame, [`crate::camera::Calib::camera_to_ego`]).
//! An empty KITTI file or an empty JSON list is a frame without detections.

use std::path::{Path, PathBuf};

use anyhow::{bail, Context, Result};

use super::frames::{open_dataset, plan, FrameInput, InputSpec};
use super::logging::Progress;
use super::FrameFailure;
use crate::camera::calibrated_size;
use crate::eval::{Benchmark, Frame, Report};
use crate::io::bevheight::Protocol;
use crate::io::{camera_label, read_ground_truth};
use crate::io::{read_dair_labels, read_kitti_detections, write_atomic, KittiObject};

#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum BenchmarkKind {
    Dair,
    Rope3d,
}

impl BenchmarkKind {
    fn benchmark(self, protocol: Protocol) -> Benchmark {
        match (self, protocol) {
            (BenchmarkKind::Dair, Protocol::Heightformer) => Benchmark::dair_v2x_i(),
            (BenchmarkKind::Rope3d, Protocol::Heightformer) => Benchmark::rope3d(),
            (BenchmarkKind::Dair, Protocol::Bevheight) => Benchmark::bevheight_dair_v2x_i(),
            (BenchmarkKind::Rope3d, Protocol::Bevheight) => Benchmark::bevheight_rope3d(),
        }
    }
}

pub struct EvalOptions {
    pub pred: PathBuf,
    pub gt: PathBuf,
    /// The benchmark; by default the one of the ground truth's layout.
    pub format: Option<BenchmarkKind>,
    pub ids: Option<Vec<String>>,
    /// The JSON report; by default `PRED/report.json`.
    pub out: Option<PathBuf>,
    /// Also write the objects as scored — ground truth and detections in the
    /// camera frame, KITTI lines — to `DIR/gt/{id}.txt` and `DIR/det/{id}.txt`,
    /// so another evaluator can be run on exactly the same boxes.
    pub write_scored: Option<PathBuf>,
    /// Ground-truth conversion and classes: the project's or BEVHeight's.
    pub protocol: Protocol,
    pub quiet: bool,
}

/// The report as written to JSON: the metrics plus what they were computed from.
#[derive(Debug, Clone, serde::Serialize)]
pub struct EvalOutcome {
    #[serde(flatten)]
    pub report: Report,
    pub gt: PathBuf,
    pub pred: PathBuf,
    pub frames_failed: usize,
    pub failures: Vec<FrameFailure>,
    #[serde(skip)]
    pub json_path: PathBuf,
}

struct PredDirs {
    txt: Vec<PathBuf>,
    json: Vec<PathBuf>,
}

fn pred_dirs(pred: &Path) -> Result<PredDirs> {
    if !pred.is_dir() {
        bail!("{}: prediction folder does not exist", pred.display());
    }
    let with = |sub: &str| -> Vec<PathBuf> {
        let d = pred.join(sub);
        if d.is_dir() {
            vec![d, pred.to_path_buf()]
        } else {
            vec![pred.to_path_buf()]
        }
    };
    Ok(PredDirs { txt: with("label_2"), json: with("label_json") })
}

/// Evaluates; frames whose files are bad are listed and left out, and the
/// report covers the rest.
pub fn run(opts: &EvalOptions) -> Result<EvalOutcome> {
    let ds = open_dataset(&opts.gt, true)?;
    let format = opts.format.unwrap_or(match ds.kind {
        crate::io::DatasetKind::DairV2xI => BenchmarkKind::Dair,
        crate::io::DatasetKind::Rope3d => BenchmarkKind::Rope3d,
    });
    let dirs = pred_dirs(&opts.pred)?;
    let failed_in_run = check_prediction_run(&opts.pred, opts.protocol)?;
    let planned = plan(&InputSpec { paths: vec![opts.gt.clone()], ids: opts.ids.clone(), need_labels: true, ..InputSpec::default() })?;

    if let Some(dir) = &opts.write_scored {
        for sub in ["gt", "det"] {
            std::fs::create_dir_all(dir.join(sub)).with_context(|| format!("{}: cannot create", dir.join(sub).display()))?;
        }
    }
    let mut frames = Vec::new();
    let mut denorms = Vec::new();
    let mut failures = Vec::new();
    let mut progress = Progress::new(planned.len(), opts.quiet);
    for p in &planned {
        let result = match (&p.input, failed_in_run.get(&p.id)) {
            (Ok(_), Some(summary)) => {
                Err(anyhow::anyhow!("the detect run marked this frame failed ({}); its prediction files are not scored", summary.display()))
            }
            (Ok(f), None) => load_pair(f, &dirs, opts.protocol),
            (Err(e), _) => Err(anyhow::anyhow!("{e}")),
        };
        match result {
            Ok((frame, denorm)) => {
                if let Some(dir) = &opts.write_scored {
                    crate::io::write_kitti_labels(&dir.join("gt").join(format!("{}.txt", p.id)), &frame.gt)?;
                    crate::io::write_kitti_labels(&dir.join("det").join(format!("{}.txt", p.id)), &frame.det)?;
                }
                frames.push(frame);
                denorms.push(denorm);
            }
            Err(e) => {
                log::error!("{}: {e:#}", p.id);
                failures.push(FrameFailure { frame: p.id.clone(), error: format!("{e:#}") });
            }
        }
        progress.tick(&p.id);
    }
    progress.finish();
    if frames.is_empty() {
        bail!("no frame could be evaluated ({})", super::failure_line(failures.len(), planned.len()));
    }
    let report = format.benchmark(opts.protocol).evaluate(&frames, &denorms);
    let json_path = opts.out.clone().unwrap_or_else(|| opts.pred.join("report.json"));
    let outcome = EvalOutcome { report, gt: opts.gt.clone(), pred: opts.pred.clone(), frames_failed: failures.len(), failures, json_path };
    let json = serde_json::to_string_pretty(&outcome)?;
    write_atomic(&outcome.json_path, json.as_bytes())?;
    Ok(outcome)
}

/// What the `detect` run that wrote PRED says of it (its `summary.json`, in
/// PRED itself, or one folder up when PRED is one input's sub-folder of a
/// run over several): predictions under another protocol are refused, and
/// the frames it marked failed are returned (id → summary path), so their
/// files, stale or partial, are not scored. Folders without a summary are
/// taken as given.
fn check_prediction_run(pred: &Path, want: Protocol) -> Result<std::collections::HashMap<String, PathBuf>> {
    let mut failed = std::collections::HashMap::new();
    let candidates = [Some(pred.join("summary.json")), pred.parent().map(|p| p.join("summary.json"))];
    for path in candidates.into_iter().flatten() {
        let Ok(text) = std::fs::read_to_string(&path) else {
            continue;
        };
        let Ok(doc) = serde_json::from_str::<serde_json::Value>(&text) else {
            continue;
        };
        if doc.get("detector").is_none() || doc.get("frames").is_none() {
            continue; // not a detect run's summary
        }
        let have = match doc.get("protocol").and_then(|v| v.as_str()) {
            Some(p) => Protocol::parse(p).map_err(|e| anyhow::anyhow!("{}: {e}", path.display()))?,
            None => Protocol::Heightformer,
        };
        if have != want {
            bail!(
                "{}: these detections were written with --protocol {}; evaluate them with --protocol {}, \
                 or run detect again with --protocol {}",
                path.display(),
                have.name(),
                have.name(),
                want.name()
            );
        }
        let group = if path.parent() == Some(pred) {
            String::new()
        } else {
            pred.file_name().map(|n| n.to_string_lossy().to_string()).unwrap_or_default()
        };
        for f in doc.get("failures").and_then(|v| v.as_array()).into_iter().flatten() {
            let Some(label) = f.get("frame").and_then(|v| v.as_str()) else { continue };
            let id = match label.split_once('/') {
                Some((g, id)) if g == group => id,
                Some(_) => continue,
                None if group.is_empty() => label,
                None => continue,
            };
            failed.insert(id.to_string(), path.clone());
        }
        return Ok(failed);
    }
    Ok(failed)
}

fn load_pair(f: &FrameInput, dirs: &PredDirs, protocol: Protocol) -> Result<(Frame, [f64; 4])> {
    let calib = f.calib.read()?;
    let size = calibrated_size(&calib, &f.image);
    let gt = read_ground_truth(f.kind(), f.label_file()?, &calib, size, protocol)?;
    let det = read_predictions(f, &calib, size, dirs)?;
    Ok((Frame { gt, det }, calib.ground().coefficients()))
}

fn read_predictions(f: &FrameInput, calib: &crate::camera::Calib, size: (u32, u32), dirs: &PredDirs) -> Result<Vec<KittiObject>> {
    let txt = dirs.txt.iter().map(|d| d.join(format!("{}.txt", f.id))).find(|p| p.is_file());
    if let Some(path) = txt {
        let objects = read_kitti_detections(&path)?;
        if let Some(i) = objects.iter().position(|o| o.score.is_none()) {
            bail!("{}: object #{i} ({}) has no score (detections need a 16th column)", path.display(), objects[i].kind);
        }
        return Ok(objects);
    }
    let json = dirs.json.iter().map(|d| d.join(format!("{}.json", f.id))).find(|p| p.is_file());
    if let Some(path) = json {
        let objects = read_dair_labels(&path)?;
        let heading = f.kind().heading();
        return objects
            .iter()
            .enumerate()
            .map(|(i, d)| {
                let Some(score) = d.score else {
                    bail!("{}: object #{i} ({}) has no `score`", path.display(), d.kind);
                };
                let mut o = camera_label(&d.to_box(), calib, heading, size);
                if d.bbox[3] > d.bbox[1] && d.bbox[2] > d.bbox[0] {
                    o.bbox = d.bbox;
                }
                o.score = Some(score);
                Ok(o)
            })
            .collect();
    }
    bail!(
        "no prediction file for frame `{}` (looked for {} and {})",
        f.id,
        dirs.txt[0].join(format!("{}.txt", f.id)).display(),
        dirs.json[0].join(format!("{}.json", f.id)).display()
    )
}
