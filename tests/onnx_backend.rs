//! The onnxruntime backend (`--features onnxruntime`) against the engine: the
//! shipped model's ONNX graph, written by the reference's exporter into a
//! scratch copy of the weights folder, on every shipped sample frame; boxes
//! within the boxes tolerance, head outputs within the stage tolerance, and
//! the CLI's `detect --backend onnxruntime` and `diff --against-onnxruntime`.
//! Bad set-ups (no graph, no library) are refused with the file named.
#![cfg(feature = "onnxruntime")]

mod cli_support;

use std::path::{Path, PathBuf};
use std::process::Command;
use std::sync::{Arc, OnceLock};

use cli_support::{heightformer, p, tmp};
use heightformer::cli::frames::{load_frame, plan, InputSpec};
use heightformer::gpu::{Gpu, GpuOptions};
use heightformer::model::diff::{compare_boxes, compare_stages, render, Dump, STAGE_TOL};
use heightformer::model::{Backend, Detection, Detector};

fn root() -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR"))
}

/// The shipped weights with their ONNX graph beside them, made once.
fn weights() -> &'static Path {
    static DIR: OnceLock<PathBuf> = OnceLock::new();
    DIR.get_or_init(|| {
        let shipped = root().join("weights/heightformer-tiny-synth");
        let dir = tmp("onnx-backend-weights");
        for f in ["manifest.json", "model.safetensors"] {
            std::fs::copy(shipped.join(f), dir.join(f)).unwrap();
        }
        let st = Command::new(root().join(".venv/bin/python"))
            .args(["-m", "heightformer_ref.onnx_export", "--weights", p(&dir), "--out", p(&dir.join("model.onnx"))])
            .env("PYTHONPATH", root().join("python"))
            .status()
            .expect("the project's .venv (python/setup_venv.sh)");
        assert!(st.success(), "onnx_export failed: {st}");
        dir
    })
}

#[test]
fn onnxruntime_gives_the_engines_boxes_on_every_shipped_sample() {
    let gpu = Arc::new(Gpu::new(&GpuOptions::from_env()).expect("a GPU adapter (lavapipe)"));
    let mut engine = Detector::load(&gpu, weights()).unwrap();
    let mut ort = Detector::onnxruntime(weights(), None).unwrap();
    assert_eq!((engine.backend(), ort.backend()), (Backend::Engine, Backend::OnnxRuntime));
    let spec = InputSpec { paths: vec![root().join("samples/dair"), root().join("samples/rope3d")], ..Default::default() };
    let frames = plan(&spec).unwrap();
    assert_eq!(frames.len(), 8, "the shipped samples");
    let mut boxes = 0;
    for f in frames {
        let loaded = load_frame(f.input.as_ref().unwrap()).unwrap();
        let e = engine.detect_raw(&loaded.image, &loaded.calib, true).unwrap();
        let o = ort.detect_raw(&loaded.image, &loaded.calib, true).unwrap();
        // The engine's head outputs and boxes are the reference here.
        let reference =
            Dump { tensors: e.captured.tensors.into_iter().filter(|t| t.0.starts_with("head.")).collect(), meta: serde_json::Value::Null };
        let diffs = compare_stages(&o.captured, &reference, STAGE_TOL);
        assert!(diffs.len() >= 6 && diffs.iter().all(|d| d.pass), "{}: head outputs\n{}", f.id, render(&diffs, STAGE_TOL));
        let want: Vec<f32> = e.detections.iter().flat_map(Detection::row).collect();
        let (d, worst) = compare_boxes(&o.detections, &want);
        assert!(d.pass, "{}: boxes {} (worst centre/size/yaw/score {worst:?})", f.id, d.note);
        assert_eq!(o.detections.len(), e.detections.len());
        boxes += e.detections.len();
    }
    assert!(boxes > 100, "{boxes} boxes over the samples: too few to compare");
}

#[test]
fn cli_detect_and_diff_run_on_onnxruntime() {
    let out = tmp("onnx-backend-detect");
    let r = heightformer(&["detect", "--quiet", "--no-pictures", "--backend", "onnxruntime", "--weights", p(weights()), "-o", p(&out)]);
    assert_eq!(r.code, 0, "{}", r.stderr);
    let summary: serde_json::Value = serde_json::from_slice(&std::fs::read(out.join("summary.json")).unwrap()).unwrap();
    assert!(summary.to_string().contains("onnxruntime"), "the summary names the backend: {summary}");
    let labels =
        std::fs::read_dir(out.join("dair/label_2")).unwrap().count() + std::fs::read_dir(out.join("rope3d/label_2")).unwrap().count();
    assert_eq!(labels, 8);

    let d = root().join("samples/dair");
    let r = heightformer(&[
        "diff",
        "--weights",
        p(weights()),
        "--image",
        p(&d.join("image/100000.jpg")),
        "--calib",
        p(&d.join("calib/camera_intrinsic/100000.json")),
        "--against-onnxruntime",
    ]);
    assert_eq!(r.code, 0, "{}{}", r.stdout, r.stderr);
    assert!(r.stdout.contains("vs onnxruntime") && r.stdout.contains("head.0.heatmap") && r.stdout.contains("boxes"), "{}", r.stdout);
}

#[test]
fn a_folder_without_the_graph_is_refused_with_the_command_that_writes_it() {
    let dir = tmp("onnx-backend-no-graph");
    for f in ["manifest.json", "model.safetensors"] {
        std::fs::copy(weights().join(f), dir.join(f)).unwrap();
    }
    let e = Detector::onnxruntime(&dir, None).err().expect("refused").to_string();
    assert!(e.contains(&dir.join("model.onnx").display().to_string()) && e.contains("heightformer_ref.onnx_export"), "{e}");
}

#[test]
fn a_missing_library_is_named() {
    let r = Command::new(env!("CARGO_BIN_EXE_heightformer"))
        .args(["detect", "--quiet", "--backend", "onnxruntime", "--weights", p(weights()), "-o", p(&tmp("onnx-backend-nolib"))])
        .env("ORT_DYLIB_PATH", "/nonexistent/libonnxruntime.so")
        .output()
        .unwrap();
    let stderr = String::from_utf8_lossy(&r.stderr);
    assert_eq!(r.status.code(), Some(2), "{stderr}");
    assert!(stderr.contains("ORT_DYLIB_PATH=/nonexistent/libonnxruntime.so: no such file"), "{stderr}");
}
