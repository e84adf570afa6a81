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
    // The engine records exactly the reference's stages, in its order.
    let manifest: serde_json::Value =
        serde_json::from_slice(&std::fs::read(golden().join("weights").join(model).join("manifest.json")).unwrap()).unwrap();
    let want: Vec<String> = serde_json::from_value(manifest["stages"].clone()).unwrap();
    let got: Vec<String> = out.captured.tensors.iter().map(|t| t.0.clone()).collect();
    assert_eq!(got, want, "{dump_name}: stage names and order");
    // The frustum geometry, f64 on both sides from the same f32 camera and
    // frustum, agrees bit for bit, so every point pools into the reference's cell.
    let geom = &out.captured.tensors.iter().find(|t| t.0 == heightformer::model::stages::GEOMETRY).expect("geometry captured").2;
    let want_geom = dump.get(heightformer::model::stages::GEOMETRY).unwrap().1;
    let differ = geom.iter().zip(want_geom).filter(|(a, b)| a.to_bits() != b.to_bits()).count();
    assert_eq!((geom.len(), differ), (want_geom.len(), 0), "{dump_name}: geometry values that differ");
    let mut diffs = compare_stages(&out.captured, &dump, STAGE_TOL);
    let (bd, _) = compare_boxes(&out.detections, dump.get("boxes").unwrap().1);
    diffs.push(bd);
    let table = render(&diffs, STAGE_TOL);
    println!("{dump_name}\n{table}");
    assert!(diffs.iter().all(|d| d.pass), "{dump_name}:\n{table}");
}

/// Every golden dump: seven micro models (basic and bottleneck ResNets, DCN,
/// ASPP, DMSC and VPF on and off, one to six head tasks) with the synthetic
/// camera, and two of them with the Rope3D and DAIR-V2X-I calibrations.
#[test]
fn every_golden_dump_matches_the_reference() {
    let Some(g) = gpu() else { return };
    let mut names: Vec<String> = std::fs::read_dir(golden().join("dumps"))
        .unwrap()
        .filter_map(|e| e.ok()?.file_name().to_str()?.strip_suffix(".safetensors").map(str::to_string))
        .collect();
    names.sort();
    assert!(names.len() >= 11, "golden dumps missing: {names:?}");
    for n in &names {
        check(&g, n);
    }
}

/// The engine's own camera inputs from the calibration files, in the model's
/// reference plane, equal those the reference computed (and recorded in the dump) for the same files.
#[test]
fn camera_inputs_from_calibration_files() {
    use heightformer::camera::{read_dair_calib, read_rope3d_calib};
    let fx = Path::new(env!("CARGO_MANIFEST_DIR")).join("python/tests/fixtures");
    let cases = [
        ("micro_basic.rope3d", read_rope3d_calib(&fx.join("rope3d/calib.txt"), &fx.join("rope3d/denorm.txt")).unwrap()),
        (
            "micro_basic.dair",
            read_dair_calib(&fx.join("dair/camera_intrinsic.json"), &fx.join("dair/virtuallidar_to_camera.json")).unwrap(),
        ),
    ];
    for (dump_name, calib) in cases {
        let dump = Dump::load(&golden().join("dumps").join(format!("{dump_name}.safetensors"))).unwrap();
        let wt = heightformer::model::Weights::load(&golden().join("weights/micro_basic")).unwrap();
        // The model lifts into its own reference plane (a Rope3D frame's road is
        // moved up to the virtual-LiDAR plane the micro configs declare).
        let calib = calib.in_reference(&wt.config.height_reference).unwrap();
        let got = CameraInputs::from_calib(&calib, (1080, 1920), &wt.config).unwrap();
        let want = CameraInputs::from_dump_json(&dump.meta["calib"]["camera"]).unwrap();
        let close = |a: &[[f32; 4]; 4], b: &[[f32; 4]; 4], what: &str| {
            for i in 0..4 {
                for j in 0..4 {
                    assert!(
                        (a[i][j] - b[i][j]).abs() <= 1e-5 * b[i][j].abs().max(1.0),
                        "{dump_name} {what}[{i}][{j}]: {} vs {}",
                        a[i][j],
                        b[i][j]
                    );
                }
            }
        };
        close(&got.intrin, &want.intrin, "intrin");
        close(&got.ida, &want.ida, "ida");
        close(&got.sensor2ego, &want.sensor2ego, "sensor2ego");
        close(&got.sensor2virtual, &want.sensor2virtual, "sensor2virtual");
        assert!((got.reference_height - want.reference_height).abs() < 1e-5);
    }
}

/// Resampling and normalisation of real pixels (a PNG, decoded losslessly by
/// both sides) reproduce the reference's network input bit for bit.
#[test]
fn preprocessing_matches_the_reference() {
    let png = Path::new(env!("CARGO_MANIFEST_DIR")).join("python/tests/fixtures/preprocess.png");
    let img = image::open(&png).unwrap().to_rgb8();
    let dump = Dump::load(&golden().join("preprocess/micro_basic.safetensors")).unwrap();
    let wt = heightformer::model::Weights::load(&golden().join("weights/micro_basic")).unwrap();
    let got = heightformer::model::preprocess::preprocess(img.as_raw(), img.width() as usize, img.height() as usize, &wt.config);
    let (shape, want) = dump.get("input").unwrap();
    assert_eq!(shape, [3, 64, 128]);
    let worst = got.iter().zip(want).map(|(a, b)| (a - b).abs()).fold(0f32, f32::max);
    assert_eq!(worst, 0.0, "preprocessing differs by up to {worst}");
}

/// A second frame on the same camera creates no buffers and no pipelines.
#[test]
fn second_frame_allocates_nothing() {
    let Some(g) = gpu() else { return };
    let dump = Dump::load(&golden().join("dumps/micro_basic.synthetic.safetensors")).unwrap();
    let net = Network::load(g.clone(), &golden().join("weights/micro_basic")).unwrap();
    let cam = net.camera_state(&CameraInputs::from_dump_json(&dump.meta["calib"]["camera"]).unwrap()).unwrap();
    let input = dump.get("input").unwrap().1;
    let first = net.run(input, &cam, false).unwrap();
    let s1 = g.stats();
    let second = net.run(input, &cam, false).unwrap();
    let s2 = g.stats();
    assert_eq!(s2.buffers_created, s1.buffers_created, "second frame created buffers");
    assert_eq!(s2.bytes_allocated, s1.bytes_allocated);
    assert_eq!(s2.pipelines_created, s1.pipelines_created, "second frame created pipelines");
    assert_eq!(s2.submits, s1.submits + 1, "a frame is one submit");
    assert_eq!(first.detections, second.detections);
}

/// DESIGN.md's stage table (`../shared/DESIGN.md` beside the repository):
/// every stage the engine's list names is one of its names, `backbone.c2` …
/// `backbone.c5`, `head.<task>.<out>`, or a finer capture inside one
/// (`bev.trunk.layer1` inside `bev.trunk`).
#[test]
fn stage_names_are_design_md_s() {
    use heightformer::model::stages;
    let design = Path::new(env!("CARGO_MANIFEST_DIR")).join("../shared/DESIGN.md");
    let Ok(text) = std::fs::read_to_string(&design) else {
        assert!(std::env::var("CI").as_deref() != Ok("true"), "{}: missing", design.display());
        return eprintln!("skipping: {} not found", design.display());
    };
    let table = text.split("## Pipeline stages").nth(1).unwrap().split("\n## ").next().unwrap();
    let mut names: Vec<String> = Vec::new();
    for row in table.lines().filter(|l| l.starts_with("| `")) {
        let cell = row.split('|').nth(1).unwrap();
        names.extend(cell.split('`').skip(1).step_by(2).map(str::to_string));
    }
    let fits = |s: &str| {
        let parts: Vec<&str> = s.split('.').collect();
        names.iter().any(|n| s == n || s.starts_with(&format!("{n}.")))
            || (1..4).any(|i| s == stages::backbone(i))
            || (parts.len() == 3
                && parts[0] == "head"
                && parts[1].parse::<usize>().is_ok()
                && names.iter().any(|n| n == "head.<task>.<out>"))
    };
    let mut ours = vec![
        stages::INPUT.to_string(),
        stages::NECK.into(),
        stages::CONTEXT.into(),
        stages::HEIGHT_FEAT.into(),
        stages::HEIGHT_PROB.into(),
    ];
    ours.extend(
        [stages::DMSC, stages::GEOMETRY, stages::VOXEL_POOL, stages::VPF, stages::BEV_TRUNK, stages::BEV_NECK, stages::BOXES]
            .map(String::from),
    );
    ours.extend((0..4).map(stages::backbone));
    ours.extend([stages::bev_trunk_layer(0), stages::head(0, "heatmap"), stages::head(5, "rot")]);
    for s in &ours {
        assert!(fits(s), "stage `{s}` is not in {}'s table ({names:?})", design.display());
    }
    assert!(names.iter().all(|n| n.contains('<') || n == "backbone.c5" || ours.contains(n)), "{names:?} vs {ours:?}");
}
