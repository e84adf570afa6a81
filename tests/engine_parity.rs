//! The engine against the PyTorch reference's golden stage dumps
//! (python/tests/golden: random-weight micro models, two cameras): every
//! stage within relative L2 1e-4, the boxes the same set within 1 cm, 1e-3
//! rad and 1e-4 in score.

use std::path::{Path, PathBuf};
use std::sync::Arc;

use heightformer::gpu::{Gpu, GpuOptions};
use heightformer::model::diff::{compare_boxes, compare_stages, render, Dump, STAGE_TOL};
use heightformer::model::{CameraInputs, Network};

fn gpu() -> Option<Arc<Gpu>> {
    match Gpu::new(&GpuOptions::from_env()) {
        Ok(g) => Some(Arc::new(g)),
        Err(e) if std::env::var("CI").is_ok_and(|v| v == "true" || v == "1") => panic!("CI=true and no GPU adapter: {e}"),
        Err(e) => {
            eprintln!("skipping GPU test: {e}");
            None
        }
    }
}

fn golden() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("python/tests/golden")
}

fn check(gpu: &Arc<Gpu>, dump_name: &str) {
    let dump = Dump::load(&golden().join("dumps").join(format!("{dump_name}.safetensors"))).unwrap();
    let model = dump_name.split('.').next().unwrap();
    let net = Network::load(gpu.clone(), &golden().join("weights").join(model)).unwrap();
    let cam = CameraInputs::from_dump_json(&dump.meta["calib"]["camera"]).unwrap();
    let want_vec: Vec<f32> = serde_json::from_value(dump.meta["calib"]["camera_vector"].clone()).unwrap();
    for (a, b) in cam.camera_vector().iter().zip(&want_vec) {
        assert!((a - b).abs() <= 1e-6 * b.abs().max(1.0), "camera vector {a} vs {b}");
    }
    let state = net.camera_state(&cam).unwrap();
    let (_, input) = dump.get("input").unwrap();
    let out = net.run(input, &state, true).unwrap();
    let mut diffs = compare_stages(&out.captured, &dump, STAGE_TOL);
    let (bd, _) = compare_boxes(&out.detections, dump.get("boxes").unwrap().1);
    diffs.push(bd);
    let table = render(&diffs, STAGE_TOL);
    println!("{dump_name}\n{table}");
    assert!(diffs.iter().all(|d| d.pass), "{dump_name}:\n{table}");
}

#[test]
fn micro_basic_both_cameras() {
    let Some(g) = gpu() else { return };
    check(&g, "micro_basic.synthetic");
    check(&g, "micro_basic.rope3d");
}

#[test]
fn micro_plain_both_cameras() {
    let Some(g) = gpu() else { return };
    check(&g, "micro_plain.synthetic");
    check(&g, "micro_plain.rope3d");
}
