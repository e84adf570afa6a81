//! Soak: thousands of frames through `heightformer detect`'s whole pipeline
//! (planning, reading and checking each frame, the network, writing its
//! files), recording resident memory, GPU buffers and pipelines over time.
//!
//! ```text
//! cargo bench --bench soak                         # 3000 frames
//! HEIGHTFORMER_SOAK_FRAMES=10000 cargo bench --bench soak
//! ```
//!
//! The frames are the eight shipped sample frames (four scenes, both layouts)
//! repeated under new ids in scratch dataset roots (hard links), so the camera
//! changes from frame to frame as in a multi-camera deployment. A row every
//! 100 frames goes to `target/soak.csv`: frames, seconds, frames per second
//! over the last 100, resident MiB, buffers, bytes and pipelines created.

use std::cell::RefCell;
use std::path::{Path, PathBuf};
use std::rc::Rc;
use std::sync::Arc;
use std::time::Instant;

use heightformer::camera::Calib;
use heightformer::cli::detect::{run, DetectOptions};
use heightformer::cli::frames::InputSpec;
use heightformer::cli::FrameDetector;
use heightformer::gpu::Gpu;
use heightformer::io::bevheight::Protocol;
use heightformer::model::Detector;
use heightformer::post::Box3d;
use image::RgbImage;

#[derive(Clone, Copy)]
struct Row {
    frames: usize,
    seconds: f64,
    fps: f64,
    rss_mib: f64,
    buffers: u64,
    bytes: u64,
    pipelines: u64,
}

fn rss_mib() -> f64 {
    let statm = std::fs::read_to_string("/proc/self/statm").unwrap_or_default();
    let pages: f64 = statm.split_whitespace().nth(1).and_then(|v| v.parse().ok()).unwrap_or(0.0);
    pages * 4096.0 / (1024.0 * 1024.0)
}

struct Recording {
    inner: Detector,
    gpu: Arc<Gpu>,
    start: Instant,
    last: (usize, f64),
    frames: usize,
    rows: Rc<RefCell<Vec<Row>>>,
}

impl FrameDetector for Recording {
    fn detect(&mut self, image: &RgbImage, calib: &Calib) -> anyhow::Result<Vec<Box3d>> {
        let out = self.inner.detect(image, calib)?;
        self.frames += 1;
        if self.frames == 1 || self.frames.is_multiple_of(100) {
            let s = self.gpu.stats();
            let t = self.start.elapsed().as_secs_f64();
            let fps = (self.frames - self.last.0) as f64 / (t - self.last.1).max(1e-9);
            self.last = (self.frames, t);
            self.rows.borrow_mut().push(Row {
                frames: self.frames,
                seconds: t,
                fps,
                rss_mib: rss_mib(),
                buffers: s.buffers_created,
                bytes: s.bytes_allocated,
                pipelines: s.pipelines_created,
            });
        }
        Ok(out)
    }
    fn describe(&self) -> String {
        format!("{} on {}", self.inner.name(), self.gpu.info().name)
    }
}

fn link(from: &Path, to: &Path) {
    std::fs::create_dir_all(to.parent().unwrap()).unwrap();
    if std::fs::hard_link(from, to).is_err() {
        std::fs::copy(from, to).unwrap();
    }
}

/// Scratch DAIR-V2X-I and Rope3D roots holding `n` frames each, the four
/// sample scenes in turn under ids 000000….
fn scratch_roots(repo: &Path, dir: &Path, n: usize) -> Vec<PathBuf> {
    let _ = std::fs::remove_dir_all(dir);
    let (d, r) = (repo.join("samples/dair"), repo.join("samples/rope3d/validation"));
    let (dd, rd) = (dir.join("dair"), dir.join("rope3d"));
    for i in 0..n {
        let src = format!("10000{}", i % 4);
        let id = format!("{i:06}");
        link(&d.join(format!("image/{src}.jpg")), &dd.join(format!("image/{id}.jpg")));
        for sub in ["calib/camera_intrinsic", "calib/virtuallidar_to_camera"] {
            link(&d.join(format!("{sub}/{src}.json")), &dd.join(format!("{sub}/{id}.json")));
        }
        link(&r.join(format!("image_2/{src}.jpg")), &rd.join(format!("validation/image_2/{id}.jpg")));
        for sub in ["calib", "denorm"] {
            link(&r.join(format!("{sub}/{src}.txt")), &rd.join(format!("validation/{sub}/{id}.txt")));
        }
    }
    vec![dd, rd]
}

fn main() {
    let repo = PathBuf::from(env!("CARGO_MANIFEST_DIR"));
    let frames: usize = std::env::var("HEIGHTFORMER_SOAK_FRAMES").ok().and_then(|v| v.parse().ok()).unwrap_or(3000);
    let scratch = repo.join("target/soak");
    let roots = scratch_roots(&repo, &scratch.join("data"), frames.div_ceil(2));
    let gpu = Arc::new(Gpu::from_env().expect("no GPU adapter"));
    println!("adapter: {}", gpu.describe());
    let rows = Rc::new(RefCell::new(Vec::new()));
    let opts = DetectOptions {
        inputs: InputSpec { paths: roots, ..InputSpec::default() },
        out: scratch.join("out"),
        weights: repo.join("weights/heightformer-tiny-synth"),
        score_threshold: 0.0,
        draw_threshold: 0.3,
        pictures: false,
        protocol: Protocol::Heightformer,
        quiet: true,
    };
    let summary = run(&opts, || {
        let inner = Detector::load(&gpu, &opts.weights)?;
        Ok(Box::new(Recording { inner, gpu: gpu.clone(), start: Instant::now(), last: (0, 0.0), frames: 0, rows: rows.clone() }))
    })
    .expect("soak run");
    let rows = rows.borrow();
    let mut csv = String::from("frames,seconds,fps,rss_mib,buffers_created,bytes_allocated,pipelines_created\n");
    for r in rows.iter() {
        csv.push_str(&format!("{},{:.2},{:.3},{:.1},{},{},{}\n", r.frames, r.seconds, r.fps, r.rss_mib, r.buffers, r.bytes, r.pipelines));
    }
    let csv_path = repo.join("target/soak.csv");
    std::fs::write(&csv_path, csv).unwrap();
    println!("{} frames ok, {} failed, {:.2} frame/s overall", summary.frames_ok, summary.frames_failed, summary.frames_per_second);
    let warm: Vec<&Row> = rows.iter().filter(|r| r.frames >= 200).collect();
    if let (Some(first), Some(last)) = (rows.first(), rows.last()) {
        println!(
            "after frame 1: {} buffers, {} pipelines; at the end: {} buffers, {} pipelines",
            first.buffers, first.pipelines, last.buffers, last.pipelines
        );
    }
    if let (Some(a), Some(b)) = (warm.first(), warm.last()) {
        let lo = warm.iter().map(|r| r.rss_mib).fold(f64::MAX, f64::min);
        let hi = warm.iter().map(|r| r.rss_mib).fold(0.0, f64::max);
        let fps_lo = warm.iter().map(|r| r.fps).fold(f64::MAX, f64::min);
        let fps_hi = warm.iter().map(|r| r.fps).fold(0.0, f64::max);
        println!(
            "resident memory from frame {} to {}: {:.1} → {:.1} MiB (range {:.1}–{:.1}); frame/s per 100 frames {:.2}–{:.2}",
            a.frames, b.frames, a.rss_mib, b.rss_mib, lo, hi, fps_lo, fps_hi
        );
        println!("buffers created from frame {} on: {}; pipelines: {}", a.frames, b.buffers - a.buffers, b.pipelines - a.pipelines);
    }
    println!("rows: {}", csv_path.display());
}
