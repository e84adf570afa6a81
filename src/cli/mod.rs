//! The command line's work, as a library so that tests can drive it: input
//! resolution (images, dataset roots, frame lists), per-frame loading with
//! its validity rules, the `detect`, `eval` and `draw` pipelines, their
//! outputs, logging and the progress bar.
//!
//! The binary (`src/bin/heightformer.rs`) parses arguments, supplies the
//! network through [`FrameDetector`], and turns results into exit codes:
//! [`EXIT_OK`], [`EXIT_FRAMES_FAILED`] (a batch finished but some frames were
//! bad; they are listed), [`EXIT_FATAL`] (bad arguments, unreadable dataset
//! root, weights, or an output that cannot be written: nothing useful ran).

pub mod args;
pub mod detect;
pub mod diff;
pub mod draw;
pub mod eval;
pub mod frames;
pub mod logging;
pub mod picture;

use image::RgbImage;

use crate::camera::Calib;
use crate::post::Box3d;

/// Everything the CLI needs from a network: one frame in, boxes out.
///
/// `detect` returns boxes after NMS in the frame's own ego frame,
/// [`Calib::camera_to_ego`]: DAIR-V2X-I's virtual LiDAR frame; for Rope3D
/// (and KITTI without a Velodyne transform) the ground frame under the
/// camera (x forward, y left, z up, origin on the road).
pub trait FrameDetector {
    fn detect(&mut self, image: &RgbImage, calib: &Calib) -> anyhow::Result<Vec<Box3d>>;
    /// One line for logs and the run summary: model name and adapter.
    fn describe(&self) -> String;
}

/// The engine, driven by the CLI.
impl FrameDetector for crate::model::Detector {
    fn detect(&mut self, image: &RgbImage, calib: &Calib) -> anyhow::Result<Vec<Box3d>> {
        Ok(crate::model::Detector::detect(self, image, calib)?)
    }
    fn describe(&self) -> String {
        crate::model::Detector::describe(self)
    }
}

/// The onnxruntime backend on a weights folder, or why this build cannot run it.
pub fn onnxruntime_detector(weights: &std::path::Path) -> anyhow::Result<crate::model::Detector> {
    #[cfg(feature = "onnxruntime")]
    {
        Ok(crate::model::Detector::onnxruntime(weights, None)?)
    }
    #[cfg(not(feature = "onnxruntime"))]
    {
        anyhow::bail!(
            "{}: this heightformer was built without the onnxruntime backend; build it with \
             `cargo build --release --features onnxruntime`",
            weights.display()
        )
    }
}

pub const EXIT_OK: u8 = 0;
pub const EXIT_FRAMES_FAILED: u8 = 1;
pub const EXIT_FATAL: u8 = 2;

/// A frame that could not be processed, with the reason (which names the file).
#[derive(Debug, Clone, PartialEq, serde::Serialize)]
pub struct FrameFailure {
    pub frame: String,
    pub error: String,
}

/// Exit code of a batch: failures are reported, the rest was processed.
pub fn batch_exit_code(failures: &[FrameFailure]) -> u8 {
    if failures.is_empty() {
        EXIT_OK
    } else {
        EXIT_FRAMES_FAILED
    }
}

/// The closing line of a batch with failures, e.g. "2 of 10 frames failed".
pub fn failure_line(failed: usize, total: usize) -> String {
    format!("{failed} of {total} frame{} failed", if total == 1 { "" } else { "s" })
}
