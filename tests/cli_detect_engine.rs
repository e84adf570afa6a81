//! `heightformer detect` with the real engine and the shipped weights, as a
//! user runs it: on the real Rope3D frame (a dataset root), and with no input
//! (the shipped samples). Outputs exist, parse, and the summary counts them.

use std::path::{Path, PathBuf};
use std::process::Command;

fn bin() -> &'static str {
    env!("CARGO_BIN_EXE_heightformer")
}

fn root() -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR"))
}

fn adapter_available() -> bool {
    match heightformer::gpu::Gpu::new(&heightformer::gpu::GpuOptions::from_env()) {
        Ok(_) => true,
        Err(e) if std::env::var("CI").is_ok_and(|v| v == "true" || v == "1") => panic!("CI=true and no GPU adapter: {e}"),
        Err(e) => {
            eprintln!("skipping GPU test: {e}");
            false
        }
    }
}

fn summary(out: &Path) -> serde_json::Value {
    serde_json::from_slice(&std::fs::read(out.join("summary.json")).unwrap()).unwrap()
}

#[test]
fn detect_on_the_real_rope3d_frame() {
    if !adapter_available() {
        return;
    }
    let out = std::env::temp_dir().join(format!("hf-detect-rope3d-{}", std::process::id()));
    let st = Command::new(bin())
        .args(["detect", "--quiet", "--draw-threshold", "0"])
        .arg(root().join("tests/fixtures/rope3d"))
        .arg("-o")
        .arg(&out)
        .status()
        .unwrap();
    assert!(st.success(), "detect failed: {st}");
    let id = "148711_yz2n151d20211124air_420_1637216135_1637217683_60_obstacle";
    for f in [format!("label_2/{id}.txt"), format!("label_json/{id}.json"), format!("vis/{id}.png"), format!("bev/{id}.png")] {
        assert!(out.join(&f).is_file(), "{f} missing");
    }
    let labels = std::fs::read_to_string(out.join(format!("label_2/{id}.txt"))).unwrap();
    let rows = labels.lines().filter(|l| !l.trim().is_empty()).count();
    let objs = heightformer::io::read_kitti_detections(&out.join(format!("label_2/{id}.txt"))).unwrap();
    assert_eq!(objs.len(), rows, "every label line parses");
    let s = summary(&out);
    assert_eq!(s["frames_ok"], 1, "{s}");
    image::open(out.join(format!("vis/{id}.png"))).unwrap();
    std::fs::remove_dir_all(&out).ok();
}

#[test]
fn detect_with_no_input_runs_the_shipped_samples() {
    if !adapter_available() {
        return;
    }
    let out = std::env::temp_dir().join(format!("hf-detect-samples-{}", std::process::id()));
    let st = Command::new(bin()).args(["detect", "--quiet", "-o"]).arg(&out).current_dir(root()).status().unwrap();
    assert!(st.success(), "detect failed: {st}");
    let s = summary(&out);
    assert_eq!(s["frames_ok"], 8, "{s}");
    assert_eq!(s["frames_failed"], 0, "{s}");
    for layout in ["dair", "rope3d"] {
        assert!(out.join(layout).join("vis").read_dir().unwrap().count() == 4, "{layout} pictures");
    }
    std::fs::remove_dir_all(&out).ok();
}
