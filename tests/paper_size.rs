//! Slow tier: the networks users deploy, at their own sizes (864×1536,
//! ResNet-50 / ResNet-101, 102.4 m and 140.8 m grids), end to end on a real
//! DAIR-V2X-I calibration (the sample frame 100000).
//!
//! - Every named configuration: a checkpoint in BEVHeight's Lightning layout
//!   (`state_dict` with `model.`-prefixed keys, BEVHeight's names and shapes,
//!   random values) goes through `export` without `--config`, which must
//!   recognise the configuration; the engine loads it and runs a frame.
//! - Parity for HeightFormer r101 and BEVHeight r50, with two weight sets:
//!   - realistic random weights (`export --random --calibrate`: BatchNorm
//!     statistics measured on the sample frames, residual branches small
//!     against the identity path, head outputs in a trained head's ranges):
//!     every stage within 1e-4 (relative L2) of the float32 reference and the
//!     same boxes (centres and sizes within 1 cm, yaw 1e-3 rad, scores 1e-4);
//!   - plain random weights, which are badly conditioned (each random conv +
//!     BN layer amplifies rounding by ~1.2, random deformable-convolution
//!     offsets of tens of pixels, a near one-hot height softmax; float32
//!     PyTorch is itself ~5e-3 from float64 at the heads).
//!
//!   Both are also judged against truth: a float64 run of the reference
//!   (`dump --float64`) is the yardstick, and at every stage the engine's
//!   relative L2 error against it must be within 8× of float32 PyTorch's own
//!   (or under 1e-6; `diff::ROUNDING_FACTOR`); the boxes likewise (plain
//!   weights: printed, not judged).
//!
//! The reference runs in the project's `.venv`. These tests take minutes on
//! lavapipe, so they are `#[ignore]`d in a plain `cargo test`; `scripts/test`
//! (and so `.ci/run`) runs them with `--ignored`.

use std::path::{Path, PathBuf};
use std::process::Command;
use std::sync::Arc;

use heightformer::camera::{read_dair_calib, read_rope3d_calib, Calib};
use heightformer::gpu::{Gpu, GpuOptions};
use heightformer::model::diff::{
    compare_boxes, compare_stages, judge_boxes_rounding, judge_rounding, render, Dump, StageDiff, Yardstick, STAGE_TOL,
};
use heightformer::model::Detector;

fn root() -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR"))
}

fn python() -> PathBuf {
    let p = root().join(".venv/bin/python");
    assert!(p.is_file(), "no .venv: run python/setup_venv.sh");
    p
}

fn gpu() -> Arc<Gpu> {
    Arc::new(Gpu::new(&GpuOptions::from_env()).expect("no GPU adapter (the slow tier needs one)"))
}

fn scratch(name: &str) -> PathBuf {
    let d = std::env::temp_dir().join(format!("heightformer-paper-{name}-{}", std::process::id()));
    std::fs::create_dir_all(&d).unwrap();
    d
}

/// Runs the reference's Python with `args`; panics with its stderr on failure.
fn py(args: &[&str]) -> String {
    let out = Command::new(python()).current_dir(root().join("python")).args(args).output().unwrap();
    assert!(out.status.success(), "python {args:?} failed:\n{}", String::from_utf8_lossy(&out.stderr));
    String::from_utf8_lossy(&out.stdout).into_owned()
}

fn s(p: &Path) -> &str {
    p.to_str().unwrap()
}

struct Sample {
    image: PathBuf,
    calib: Calib,
    calib_args: Vec<String>,
}

fn dair_sample() -> Sample {
    let d = root().join("samples/dair/calib");
    let (k, e) = (d.join("camera_intrinsic/100000.json"), d.join("virtuallidar_to_camera/100000.json"));
    Sample {
        image: root().join("samples/png/dair-100000.png"),
        calib: read_dair_calib(&k, &e).unwrap(),
        calib_args: vec!["--dair-intrinsic".into(), s(&k).into(), "--dair-extrinsic".into(), s(&e).into()],
    }
}

fn rope3d_sample() -> Sample {
    let r = root().join("samples/rope3d/validation");
    let (c, d) = (r.join("calib/100001.txt"), r.join("denorm/100001.txt"));
    Sample {
        image: r.join("image_2/100001.jpg"),
        calib: read_rope3d_calib(&c, &d).unwrap(),
        calib_args: vec!["--rope3d-calib".into(), s(&c).into(), "--rope3d-denorm".into(), s(&d).into()],
    }
}

/// Writes a random checkpoint of `config` in BEVHeight's Lightning layout.
const LIGHTNING_CHECKPOINT: &str = r#"
import sys, torch
from heightformer_ref import export, model
name, path = sys.argv[1], sys.argv[2]
torch.save(export.bevheight_checkpoint(model.randomize_(model.build(name), seed=3)), path)
"#;

#[test]
#[ignore = "slow tier (minutes): scripts/test runs it"]
fn every_configuration_exports_from_a_bevheight_checkpoint_and_runs_a_frame() {
    let names: Vec<String> = serde_json::from_str(&py(&[
        "-c",
        "import json; from heightformer_ref import configs, export; \
         print(json.dumps([n for n in configs.CONFIGS if not n.startswith('micro') and n not in export.CONFIG_ALIASES and n != 'tiny']))",
    ]))
    .unwrap();
    assert!(names.len() >= 10, "{names:?}");
    let gpu = gpu();
    let tmp = scratch("configs");
    for name in &names {
        let t = std::time::Instant::now();
        let ckpt = tmp.join(format!("{name}.ckpt"));
        let out = tmp.join(name);
        py(&["-c", LIGHTNING_CHECKPOINT, name, s(&ckpt)]);
        // No --config: the export recognises the configuration from the shapes.
        py(&["-m", "heightformer_ref.export", "--checkpoint", s(&ckpt), "--no-onnx", "--out", s(&out)]);
        std::fs::remove_file(&ckpt).ok();
        let manifest: serde_json::Value = serde_json::from_slice(&std::fs::read(out.join("manifest.json")).unwrap()).unwrap();
        assert_eq!(manifest["config"]["name"], name.as_str(), "{name}: export picked another configuration");
        let mut det = Detector::load(&gpu, &out).unwrap_or_else(|e| panic!("{name}: {e}"));
        let ground = manifest["config"]["height_reference"]["plane"] == "ground";
        let sample = if ground { rope3d_sample() } else { dair_sample() };
        let img = image::open(&sample.image).unwrap().to_rgb8();
        let run = det.detect_raw(&img, &sample.calib, false).unwrap_or_else(|e| panic!("{name}: {e}"));
        // Random weights can overflow exp() of the size outputs (and so the
        // bottom z, centre minus half the height); everything else a box
        // holds must be a number.
        let bad =
            run.detections.iter().find(|d| ![d.x, d.y, d.yaw, d.vx, d.vy].iter().all(|v| v.is_finite()) || !(0.0..=1.0).contains(&d.score));
        assert!(bad.is_none(), "{name}: {bad:?}");
        assert!(
            run.detections.len()
                <= manifest["config"]["nms"]["post_max_size"].as_u64().unwrap() as usize
                    * manifest["config"]["head"]["tasks"].as_array().unwrap().len()
        );
        println!("{name}: exported, loaded and ran a frame ({} boxes) in {:.1} s", run.detections.len(), t.elapsed().as_secs_f64());
        std::fs::remove_dir_all(&out).ok();
    }
    std::fs::remove_dir_all(&tmp).ok();
}

/// Exports `config` (realistic: trained-like statistics from the samples; or
/// plain random), dumps the reference on the DAIR sample with its float64
/// run, and judges the engine against both. Returns the table.
fn parity(config: &str, calibrated: bool) -> String {
    let kind = if calibrated { "realistic (calibrated) random weights" } else { "plain random weights" };
    let tmp = scratch(&format!("{config}-{}", if calibrated { "calibrated" } else { "plain" }));
    let weights = tmp.join("weights");
    let mut export =
        vec!["-m", "heightformer_ref.export", "--random", "--config", config, "--seed", "1", "--no-onnx", "--out", s(&weights)];
    let dair = root().join("samples/dair");
    if calibrated {
        export.extend(["--calibrate", s(&dair), "--calibrate-frames", "4"]);
    }
    py(&export);
    let sample = dair_sample();
    let dump_path = tmp.join("dump.safetensors");
    let mut dump = vec!["-m", "heightformer_ref.dump", "--weights", s(&weights), "--image", s(&sample.image), "--out", s(&dump_path)];
    dump.extend(sample.calib_args.iter().map(String::as_str));
    dump.push("--float64");
    py(&dump);
    let reference = Dump::load(&dump_path).unwrap();
    let y = Yardstick::load(&reference.yardstick_path(&dump_path).expect("dump --float64 names its float64 run")).unwrap();
    let gpu = gpu();
    let mut det = Detector::load(&gpu, &weights).unwrap();
    let img = image::open(&sample.image).unwrap().to_rgb8();
    let run = det.detect_raw(&img, &sample.calib, true).unwrap();
    let mut diffs = compare_stages(&run.captured, &reference, STAGE_TOL);
    diffs.push(compare_boxes(&run.detections, reference.get("boxes").unwrap().1).0);
    let against_f32 = render(&diffs, STAGE_TOL);
    println!("{config}, {kind}, against the float32 reference:\n{against_f32}");
    if calibrated {
        assert!(diffs.iter().all(|d| d.pass), "{config}, {kind}, against the float32 reference:\n{against_f32}");
    }
    judge_rounding(&mut diffs, &run.captured, &reference, &y);
    judge_boxes_rounding(diffs.last_mut().unwrap(), &run.detections, &reference, &y);
    assert!(diffs.iter().all(|d| d.rounding.is_some() || d.name == "boxes"), "a stage without its float64 value");
    let table = render(&diffs, STAGE_TOL);
    println!("{config}, {kind}, float64 yardstick:\n{table}");
    assert!(diffs.len() > 40, "{config}: only {} stages compared", diffs.len());
    // Plain random weights: the stages. Their boxes are printed, not judged:
    // exp() of the size outputs overflows float32, centres reach 1e15 m, and
    // which of hundreds of such boxes survive NMS is decided by rounding.
    let judged = |d: &&StageDiff| calibrated || d.name != "boxes";
    assert!(diffs.iter().filter(judged).all(|d| d.pass), "{config}, {kind}:\n{table}");
    std::fs::remove_dir_all(&tmp).ok();
    table
}

#[test]
#[ignore = "slow tier (minutes): scripts/test runs it"]
fn heightformer_r101_matches_the_reference_at_864x1536() {
    parity("heightformer_r101_dair", true);
    parity("heightformer_r101_dair", false);
}

#[test]
#[ignore = "slow tier (minutes): scripts/test runs it"]
fn bevheight_r50_matches_the_reference_at_864x1536() {
    parity("bevheight_r50_dair_102", true);
    parity("bevheight_r50_dair_102", false);
}
