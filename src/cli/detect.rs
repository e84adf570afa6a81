//! `heightformer detect`: the network over images or datasets, writing per
//! frame a KITTI label file with scores, a DAIR-V2X-I-style JSON, the boxes
//! drawn on the image and a bird's-eye view, and a run summary.
//!
//! Output layout (under `--out`, per input group when a run has several):
//!
//! ```text
//! label_2/{id}.txt      KITTI lines + score: camera frame, bottom centre, h w l, ry
//!                       (`--protocol bevheight`: BEVHeight's result lines, see
//!                       [`crate::io::bevheight`])
//! label_json/{id}.json  DAIR-V2X-I objects: ego-frame centre, yaw, 2D box, score
//! vis/{id}.png          3D boxes on the image, coloured by class, with scores
//! bev/{id}.png          bird's-eye view, 10 m grid, field of view
//! summary.json          the run (frames, failures, boxes per class, speed, adapter)
//! ```

use std::collections::BTreeMap;
use std::fmt;
use std::path::{Path, PathBuf};
use std::time::Instant;

use anyhow::{anyhow, bail, Context, Result};

use super::draw::{create_dir, out_dir};
use super::frames::{load_frame, plan, FrameInput, InputSpec};
use super::logging::Progress;
use super::picture::{bird_eye_view, boxes_on_image};
use super::{failure_line, FrameDetector, FrameFailure};
use crate::io::bevheight::{self, Protocol};
use crate::io::{camera_label, FrameKind, Heading};
use crate::io::{write_atomic, write_dair_labels, write_kitti_labels, DairObject, DatasetKind};
use crate::post::Box3d;

/// The model shipped with the repository, relative to its root.
pub const SHIPPED_WEIGHTS: &str = "weights/heightformer-tiny-synth";
/// Sample frames shipped with the repository, relative to its root.
pub const SHIPPED_SAMPLES: [&str; 2] = ["samples/dair", "samples/rope3d"];

/// Finds a path shipped with the repository: relative to the working
/// directory, then to the folders above the executable (a `target/release`
/// build), then to the source tree the binary was built from.
pub fn find_shipped(rel: &str) -> Option<PathBuf> {
    let mut bases: Vec<PathBuf> = vec![PathBuf::from(".")];
    if let Ok(exe) = std::env::current_exe() {
        bases.extend(exe.ancestors().skip(1).take(4).map(Path::to_path_buf));
    }
    bases.push(PathBuf::from(env!("CARGO_MANIFEST_DIR")));
    bases.into_iter().map(|b| b.join(rel)).find(|p| p.exists())
}

pub struct DetectOptions {
    pub inputs: InputSpec,
    pub out: PathBuf,
    pub weights: PathBuf,
    /// Boxes below this score are left out of every output.
    pub score_threshold: f32,
    /// Boxes below this score are not drawn (label files keep them).
    pub draw_threshold: f32,
    /// Whether to write the two PNG pictures per frame.
    pub pictures: bool,
    /// Conventions of the `label_2` files (BEVHeight's result writer, or ours).
    pub protocol: Protocol,
    pub quiet: bool,
}

/// What a run did; written as `summary.json` and printed.
#[derive(Debug, Clone, serde::Serialize)]
pub struct DetectSummary {
    pub detector: String,
    pub weights: PathBuf,
    pub out: PathBuf,
    pub frames: usize,
    pub frames_ok: usize,
    pub frames_failed: usize,
    pub failures: Vec<FrameFailure>,
    pub boxes: usize,
    pub boxes_per_class: BTreeMap<String, usize>,
    /// Boxes scoring at least the drawing threshold, the ones worth a look.
    pub boxes_drawn: usize,
    pub boxes_drawn_per_class: BTreeMap<String, usize>,
    pub draw_threshold: f32,
    pub score_threshold: f32,
    /// Conventions of the `label_2` files.
    pub protocol: Protocol,
    /// Wall time of the whole batch, reading and writing included.
    pub seconds: f64,
    pub frames_per_second: f64,
    /// Time inside the network only.
    pub network_seconds: f64,
    pub network_frames_per_second: f64,
}

impl fmt::Display for DetectSummary {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        writeln!(f, "detector   {}", self.detector)?;
        writeln!(
            f,
            "frames     {} ok, {} failed, {:.2} s ({:.2} frame/s; network {:.2} frame/s)",
            self.frames_ok, self.frames_failed, self.seconds, self.frames_per_second, self.network_frames_per_second
        )?;
        write!(
            f,
            "boxes      {} scoring ≥ {} ({} in all, score ≥ {})",
            self.boxes_drawn, self.draw_threshold, self.boxes, self.score_threshold
        )?;
        for (class, n) in &self.boxes_per_class {
            let drawn = self.boxes_drawn_per_class.get(class).copied().unwrap_or(0);
            write!(f, "\n  {class:<12} {drawn:>6} ({n} in all)")?;
        }
        write!(f, "\noutputs    {}", self.out.display())?;
        if self.frames_failed > 0 {
            write!(f, "\n{}", failure_line(self.frames_failed, self.frames))?;
        }
        Ok(())
    }
}

fn rate(n: usize, secs: f64) -> f64 {
    if secs > 0.0 {
        n as f64 / secs
    } else {
        0.0
    }
}

/// Runs the detector over the inputs. `open` builds the network; it is
/// called once, after the inputs are resolved and the output folders
/// exist, so argument and dataset mistakes surface before a model loads.
pub fn run(opts: &DetectOptions, open: impl FnOnce() -> Result<Box<dyn FrameDetector>>) -> Result<DetectSummary> {
    let planned = plan(&opts.inputs)?;
    if opts.protocol == Protocol::Bevheight {
        if let Some(f) = planned.iter().filter_map(|p| p.input.as_ref().ok()).find(|f| f.kind() == FrameKind::Kitti) {
            bail!(
                "--protocol bevheight: BEVHeight's result writer handles DAIR-V2X-I and Rope3D \
                 frames; {} is a KITTI calibration",
                f.calib.primary().display()
            );
        }
    }
    check_outputs_spare_inputs(opts, &planned)?;
    let mut groups: Vec<&str> = planned.iter().map(|p| p.group.as_str()).collect();
    groups.dedup();
    let mut subs = vec!["label_2", "label_json"];
    if opts.pictures {
        subs.extend(["vis", "bev"]);
    }
    for g in &groups {
        for sub in &subs {
            create_dir(&out_dir(&opts.out, g, sub))?;
        }
    }
    let mut detector = open()?;
    log::info!("{} frame(s), {}", planned.len(), detector.describe());

    let start = Instant::now();
    let mut network_seconds = 0.0;
    let mut summary = DetectSummary {
        detector: detector.describe(),
        weights: opts.weights.clone(),
        out: opts.out.clone(),
        frames: planned.len(),
        frames_ok: 0,
        frames_failed: 0,
        failures: Vec::new(),
        boxes: 0,
        boxes_per_class: BTreeMap::new(),
        boxes_drawn: 0,
        boxes_drawn_per_class: BTreeMap::new(),
        draw_threshold: opts.draw_threshold,
        score_threshold: opts.score_threshold,
        protocol: opts.protocol,
        seconds: 0.0,
        frames_per_second: 0.0,
        network_seconds: 0.0,
        network_frames_per_second: 0.0,
    };
    let mut progress = Progress::new(planned.len(), opts.quiet);
    for p in &planned {
        let label = p.label();
        let result = match &p.input {
            Ok(f) => detect_frame(detector.as_mut(), f, opts, &p.group, &mut network_seconds),
            Err(e) => Err(anyhow!("{e}")),
        };
        match result {
            Ok(boxes) => {
                summary.frames_ok += 1;
                summary.boxes += boxes.len();
                for b in &boxes {
                    *summary.boxes_per_class.entry(b.label.clone()).or_insert(0) += 1;
                    if b.score >= opts.draw_threshold {
                        summary.boxes_drawn += 1;
                        *summary.boxes_drawn_per_class.entry(b.label.clone()).or_insert(0) += 1;
                    }
                }
                log::debug!("{label}: {} boxes", boxes.len());
            }
            Err(e) => {
                // A failed frame leaves no files: neither this run's partial
                // ones nor an earlier run's.
                let mut error = format!("{e:#}");
                for path in all_frame_outputs(opts, &p.group, &p.id) {
                    match std::fs::remove_file(&path) {
                        Ok(()) => log::debug!("{label}: removed {}", path.display()),
                        Err(r) if r.kind() == std::io::ErrorKind::NotFound => {}
                        Err(r) => error.push_str(&format!(" (and {} could not be removed: {r})", path.display())),
                    }
                }
                log::error!("{label}: {error}");
                summary.failures.push(FrameFailure { frame: label.clone(), error });
            }
        }
        progress.tick(&label);
    }
    progress.finish();
    summary.frames_failed = summary.failures.len();
    summary.seconds = start.elapsed().as_secs_f64();
    summary.frames_per_second = rate(summary.frames_ok, summary.seconds);
    summary.network_seconds = network_seconds;
    summary.network_frames_per_second = rate(summary.frames_ok, network_seconds);
    let path = opts.out.join("summary.json");
    let json = serde_json::to_string_pretty(&summary).context("cannot serialise the run summary")?;
    write_atomic(&path, json.as_bytes())?;
    Ok(summary)
}

/// Every output file a frame may have, in writing order: labels, JSON,
/// then the two pictures (written only with `pictures`, but an earlier run
/// into the same folder may have left them).
fn all_frame_outputs(opts: &DetectOptions, group: &str, id: &str) -> [PathBuf; 4] {
    [
        out_dir(&opts.out, group, "label_2").join(format!("{id}.txt")),
        out_dir(&opts.out, group, "label_json").join(format!("{id}.json")),
        out_dir(&opts.out, group, "vis").join(format!("{id}.png")),
        out_dir(&opts.out, group, "bev").join(format!("{id}.png")),
    ]
}

/// Refuses an output folder whose files would replace a frame's inputs or
/// labels (e.g. `-o ROOT/validation` for a Rope3D root: its `label_2`).
fn check_outputs_spare_inputs(opts: &DetectOptions, planned: &[super::frames::Planned]) -> Result<()> {
    use std::collections::{HashMap, HashSet};
    let canon = |p: &Path| std::fs::canonicalize(p).ok();
    let mut inputs = HashSet::new();
    for f in planned.iter().filter_map(|p| p.input.as_ref().ok()) {
        let mut files = vec![f.image.clone(), f.calib.primary().to_path_buf()];
        match &f.calib {
            super::frames::CalibSource::Dair { extrinsic, .. } => files.push(extrinsic.clone()),
            super::frames::CalibSource::Rope3d { denorm, .. } => files.push(denorm.clone()),
            super::frames::CalibSource::Kitti { .. } => {}
        }
        files.extend(f.label.clone());
        inputs.extend(files.iter().filter_map(|p| canon(p)));
    }
    let mut dirs: HashMap<PathBuf, Option<PathBuf>> = HashMap::new();
    for p in planned {
        for out in all_frame_outputs(opts, &p.group, &p.id) {
            let (Some(dir), Some(name)) = (out.parent(), out.file_name()) else { continue };
            let real = dirs.entry(dir.to_path_buf()).or_insert_with(|| canon(dir));
            if let Some(real) = real {
                let target = real.join(name);
                if inputs.contains(&target) {
                    bail!(
                        "{}: writing detections there would replace the input file {}; choose an \
                         output folder outside the dataset's own folders (-o)",
                        opts.out.display(),
                        target.display()
                    );
                }
            }
        }
    }
    Ok(())
}

/// A box the writers can represent: finite numbers, positive size.
fn usable(b: &Box3d) -> bool {
    b.center.is_finite()
        && b.yaw.is_finite()
        && b.score.is_finite()
        && [b.size.l, b.size.w, b.size.h].iter().all(|v| v.is_finite() && *v > 0.0)
}

fn detect_frame(
    detector: &mut dyn FrameDetector,
    f: &FrameInput,
    opts: &DetectOptions,
    group: &str,
    network_seconds: &mut f64,
) -> Result<Vec<Box3d>> {
    let lf = load_frame(f)?;
    let t = Instant::now();
    let raw = detector.detect(&lf.image, &lf.calib)?;
    *network_seconds += t.elapsed().as_secs_f64();
    let above: Vec<Box3d> = raw.into_iter().filter(|b| b.score >= opts.score_threshold).collect();
    let n_above = above.len();
    let boxes: Vec<Box3d> = above.into_iter().filter(usable).collect();
    let dropped = n_above - boxes.len();
    if dropped > 0 {
        log::warn!("{}: {dropped} box(es) with non-finite or non-positive values left out", f.id);
    }

    let kind = f.kind();
    // Label files are in the calibrated frame's pixels, like the dataset's own.
    let labels: Vec<_> = boxes.iter().map(|b| camera_label(b, &lf.file_calib, kind.heading(), lf.file_size)).collect();
    let outputs = all_frame_outputs(opts, group, &f.id);
    let label_path = &outputs[0];
    match opts.protocol {
        Protocol::Heightformer => write_kitti_labels(label_path, &labels)?,
        Protocol::Bevheight => {
            let layout = match kind {
                FrameKind::Dair => DatasetKind::DairV2xI,
                _ => DatasetKind::Rope3d,
            };
            let mut text = String::new();
            for (b, o) in boxes.iter().zip(&labels) {
                let yaw = bevheight::model_yaw(layout, b, o.ry);
                if let Some(r) = bevheight::result_object(layout, b, yaw, &lf.file_calib) {
                    text.push_str(&bevheight::result_line(&r));
                    text.push('\n');
                }
            }
            write_atomic(label_path, text.as_bytes())?;
        }
    }
    let dair: Vec<DairObject> = boxes.iter().zip(&labels).map(|(b, o)| DairObject::from_box(b, o.bbox, o.alpha)).collect();
    write_dair_labels(&outputs[1], &dair)?;

    if opts.pictures {
        let shown: Vec<_> = boxes
            .iter()
            .filter(|b| b.score >= opts.draw_threshold)
            .map(|b| camera_label(b, &lf.calib, Heading::Ground, lf.image.dimensions()))
            .collect();
        let title = format!("{}  {} boxes", f.id, shown.len());
        boxes_on_image(&lf.image, &lf.calib, &shown, false, &title).save_png(&outputs[2])?;
        bird_eye_view(&lf.calib, &shown, lf.image.width(), &title).save_png(&outputs[3])?;
    }
    Ok(boxes)
}
