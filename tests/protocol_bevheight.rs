//! `--protocol bevheight` against BEVHeight's own converters, field by field,
//! on the shipped synthetic sample frames (both layouts). The expected values
//! are computed here from the formulas of the official repository
//! (ADLab-AutoDrive/BEVHeight, commit dfc9cba), file and line cited at each:
//!
//! - `scripts/data_converter/gen_kitti/label_lidarcoord_to_cameracoord.py`,
//!   `label_json2kitti.py`, `rewrite_label` / `label_filter` (DAIR-V2X-I ground truth);
//! - `scripts/data_converter/rope2kitti.py` (Rope3D ground truth);
//! - `evaluators/result2kitti.py` and `scripts/gen_info_rope3d.py` (detections).

mod cli_support;

use std::collections::HashMap;
use std::f64::consts::{FRAC_PI_2, PI};
use std::path::{Path, PathBuf};

use glam::{DMat3, DVec3};
use heightformer::camera::Calib;
use heightformer::cli::detect::{run, DetectOptions};
use heightformer::cli::eval::{self, EvalOptions};
use heightformer::cli::frames::{plan, InputSpec};
use heightformer::cli::FrameDetector;
use heightformer::io::bevheight::Protocol;
use heightformer::io::read_ground_truth;
use heightformer::io::read_kitti_labels;
use heightformer::post::{Box3d, Dims};
use image::RgbImage;
use serde_json::Value;

fn samples() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("samples")
}

fn num(v: &Value) -> f64 {
    match v {
        Value::Number(n) => n.as_f64().unwrap(),
        Value::String(s) => s.parse().unwrap(),
        _ => panic!("not a number: {v}"),
    }
}

fn json(path: &Path) -> Value {
    serde_json::from_str(&std::fs::read_to_string(path).unwrap()).unwrap()
}

/// `virtuallidar_to_camera`: (R, t) with p_cam = R p + t.
fn dair_extrinsic(id: &str) -> (DMat3, DVec3) {
    let e = json(&samples().join(format!("dair/calib/virtuallidar_to_camera/{id}.json")));
    let r: Vec<f64> = e["rotation"].as_array().unwrap().iter().flat_map(|row| row.as_array().unwrap().iter().map(num)).collect();
    let t: Vec<f64> = e["translation"].as_array().unwrap().iter().map(|v| num(&v[0])).collect();
    (DMat3::from_cols_array(&[r[0], r[3], r[6], r[1], r[4], r[7], r[2], r[5], r[8]]), DVec3::new(t[0], t[1], t[2]))
}

fn dair_k(id: &str) -> DMat3 {
    let k: Vec<f64> =
        json(&samples().join(format!("dair/calib/camera_intrinsic/{id}.json")))["cam_K"].as_array().unwrap().iter().map(num).collect();
    DMat3::from_cols_array(&[k[0], k[3], k[6], k[1], k[4], k[7], k[2], k[5], k[8]])
}

fn rope_dir() -> PathBuf {
    samples().join("rope3d/validation")
}

fn rope_k(id: &str) -> DMat3 {
    let text = std::fs::read_to_string(rope_dir().join(format!("calib/{id}.txt"))).unwrap();
    let p: Vec<f64> = text.split_whitespace().skip(1).take(12).map(|v| v.parse().unwrap()).collect();
    DMat3::from_cols_array(&[p[0], p[4], p[8], p[1], p[5], p[9], p[2], p[6], p[10]])
}

/// Rope3D camera → "lidar" (ego) frame, `gen_info_rope3d.py:56-86`
/// (`get_cam2lidar`): R1 = Rodrigues(axis = t̂ × ŷ / |…|, angle acos(t̂·ŷ)),
/// t̂ = −n/|n|; rotation Rz·Rx·R1 with Rx = [[1,0,0],[0,0,1],[0,−1,0]],
/// Rz = [[0,1,0],[−1,0,0],[0,0,1]]; translation (0, 0, |d|/|n|).
/// Returns the inverse, `Tr_velo_to_cam` (`result2kitti.py:81-86`).
fn rope_velo_to_cam(id: &str) -> (DMat3, DVec3) {
    let d: Vec<f64> = std::fs::read_to_string(rope_dir().join(format!("denorm/{id}.txt")))
        .unwrap()
        .split_whitespace()
        .map(|v| v.parse().unwrap())
        .collect();
    let n = DVec3::new(d[0], d[1], d[2]);
    let t_hat = -n / n.length();
    let axis = t_hat.cross(DVec3::Y).normalize();
    let r1 = DMat3::from_axis_angle(axis, t_hat.dot(DVec3::Y).acos());
    let rx = DMat3::from_cols_array(&[1.0, 0.0, 0.0, 0.0, 0.0, -1.0, 0.0, 1.0, 0.0]);
    let rz = DMat3::from_cols_array(&[0.0, -1.0, 0.0, 1.0, 0.0, 0.0, 0.0, 0.0, 1.0]);
    let rot = rz * rx * r1;
    let trans = DVec3::new(0.0, 0.0, d[3].abs() / n.length());
    (rot.transpose(), -(rot.transpose() * trans))
}

/// `normalize_angle` (`result2kitti.py:90-97`): arctan(tan a), + π if cos a < 0.
fn normalize_angle(a: f64) -> f64 {
    a.tan().atan() + if a.cos() < 0.0 { PI } else { 0.0 }
}

/// `get_camera_3d_8points` (`result2kitti.py:99-121`; the same in
/// `label_lidarcoord_to_cameracoord.py:55-85`): corner 0 − corner 3 is l along
/// the yaw; yaw_cam = atan2(−dz, dx); alpha = yaw_cam − atan2(x, z) of the
/// bottom centre in the camera, wrapped once each way, then normalised.
fn corner_alpha(r: DMat3, t: DVec3, bottom: DVec3, l: f64, yaw: f64) -> f64 {
    let d = r * (DVec3::new(yaw.cos(), yaw.sin(), 0.0) * l);
    let c = r * bottom + t;
    let mut a = f64::atan2(-d.z, d.x) - c.x.atan2(c.z);
    if a > PI {
        a -= 2.0 * PI;
    }
    if a <= -PI {
        a += 2.0 * PI;
    }
    normalize_angle(a)
}

fn close(a: f64, b: f64, tol: f64, what: &str) {
    assert!((a - b).abs() <= tol, "{what}: {a} vs {b}");
}

/// A written field: Python's `str(round(v, 4))` — a decimal point and at most
/// four decimals — whose value is `want` rounded to four decimals.
fn field(text: &str, want: f64, what: &str) {
    let (_, dec) = text.split_once('.').unwrap_or_else(|| panic!("{what}: `{text}` has no decimal point"));
    assert!(!dec.is_empty() && dec.len() <= 4 && dec.chars().all(|c| c.is_ascii_digit()), "{what}: `{text}`");
    let got: f64 = text.parse().unwrap();
    close(got, (want * 1e4).round() / 1e4, 1.01e-4, what);
}

// ------------------------------------------------------------------ ground truth

#[test]
fn dair_ground_truth_is_converted_as_label_json2kitti_does() {
    let root = samples().join("dair");
    let planned = plan(&InputSpec { paths: vec![root.clone()], need_labels: true, ..InputSpec::default() }).unwrap();
    let mut checked = 0;
    for p in planned {
        let f = p.input.unwrap();
        let calib = f.calib.read().unwrap();
        let got = read_ground_truth(f.kind(), f.label.as_deref().unwrap(), &calib, (960, 540), Protocol::Bevheight).unwrap();
        let (r, t) = dair_extrinsic(&f.id);
        let objects = json(&root.join(format!("label/camera/{}.json", f.id)));
        // label_filter (dair2kitti / label_json2kitti.py:78-94) keeps w > 0.
        let kept: Vec<&Value> = objects.as_array().unwrap().iter().filter(|o| num(&o["3d_dimensions"]["w"]) > 0.0).collect();
        assert_eq!(got.len(), kept.len(), "{}", f.id);
        for (g, o) in got.iter().zip(kept) {
            let ty = o["type"].as_str().unwrap();
            // rewrite_txt (label_json2kitti.py:40-69): Truck/Van/Bus → Car.
            let want_kind = match ty {
                "Truck" | "Van" | "Bus" => "Car",
                "Tricyclist" | "Motorcyclist" | "Barrowlist" => "Cyclist",
                other => other,
            };
            assert_eq!(g.kind, want_kind);
            let (h, w, l) = (num(&o["3d_dimensions"]["h"]), num(&o["3d_dimensions"]["w"]), num(&o["3d_dimensions"]["l"]));
            let loc = &o["3d_location"];
            let theta = num(&o["rotation"]);
            // label_lidarcoord_to_cameracoord.py:119,127: bottom centre, then [R | t].
            let bottom = DVec3::new(num(&loc["x"]), num(&loc["y"]), num(&loc["z"]) - h / 2.0);
            let want_loc = r * bottom + t;
            assert!((g.location - want_loc).length() < 1e-9, "{:?} vs {want_loc:?}", g.location);
            // label_json2kitti.py:23: ry = −π/2 − rotation.
            close(g.ry, -FRAC_PI_2 - theta, 1e-12, "ry");
            close(g.alpha, corner_alpha(r, t, bottom, l, theta), 1e-9, "alpha");
            // label_json2kitti.py:10-20: states and 2D box copied, h w l.
            close(g.truncated, num(&o["truncated_state"]), 0.0, "truncated");
            assert_eq!(g.occluded as f64, num(&o["occluded_state"]));
            let b = &o["2d_box"];
            assert_eq!(g.bbox, [num(&b["xmin"]), num(&b["ymin"]), num(&b["xmax"]), num(&b["ymax"])]);
            assert_eq!((g.dims.h, g.dims.w, g.dims.l), (h, w, l));
            checked += 1;
        }
    }
    assert!(checked > 40, "{checked}");
}

#[test]
fn dair_classes_and_filter_on_written_labels() {
    let root = cli_support::tmp("protocol_dair_classes");
    let id = "100000";
    for sub in ["image", "calib/camera_intrinsic", "calib/virtuallidar_to_camera", "label/camera"] {
        std::fs::create_dir_all(root.join(sub)).unwrap();
    }
    let s = samples().join("dair");
    std::fs::copy(s.join(format!("image/{id}.jpg")), root.join(format!("image/{id}.jpg"))).unwrap();
    for sub in ["calib/camera_intrinsic", "calib/virtuallidar_to_camera"] {
        std::fs::copy(s.join(format!("{sub}/{id}.json")), root.join(format!("{sub}/{id}.json"))).unwrap();
    }
    let object = |ty: &str, w: f64| {
        format!(
            r#"{{"type": "{ty}", "truncated_state": 1, "occluded_state": 2, "alpha": 0.1,
               "2d_box": {{"xmin": 1, "ymin": 2, "xmax": 30, "ymax": 40}},
               "3d_dimensions": {{"h": "1.5", "w": "{w}", "l": "4.0"}},
               "3d_location": {{"x": "20", "y": "1", "z": "-1.2"}}, "rotation": "0.3"}}"#
        )
    };
    let types = ["Truck", "Bus", "Tricyclist", "Barrowlist", "Motorcyclist", "Trafficcone", "Pedestrian", "Car"];
    let mut objs: Vec<String> = types.iter().map(|t| object(t, 1.8)).collect();
    objs.push(object("Car", 0.0)); // w = 0: dropped by label_filter
    std::fs::write(root.join(format!("label/camera/{id}.json")), format!("[{}]", objs.join(","))).unwrap();
    let f = plan(&InputSpec { paths: vec![root.clone()], need_labels: true, ..InputSpec::default() }).unwrap().remove(0).input.unwrap();
    let calib = f.calib.read().unwrap();
    let got = read_ground_truth(f.kind(), f.label.as_deref().unwrap(), &calib, (960, 540), Protocol::Bevheight).unwrap();
    let kinds: Vec<&str> = got.iter().map(|o| o.kind.as_str()).collect();
    assert_eq!(kinds, ["Car", "Car", "Cyclist", "Cyclist", "Cyclist", "Trafficcone", "Pedestrian", "Car"]);
    assert!(got.iter().all(|o| o.truncated == 1.0 && o.occluded == 2));
    // The project's own conversion keeps the dataset's classes and the exact heading.
    let own = read_ground_truth(f.kind(), f.label.as_deref().unwrap(), &calib, (960, 540), Protocol::Heightformer).unwrap();
    assert_eq!(own.len(), 9);
    assert_eq!(own[0].kind, "Truck");
}

#[test]
fn rope3d_ground_truth_is_converted_as_rope2kitti_does() {
    let dir = cli_support::tmp("protocol_rope_gt");
    let src = rope_dir();
    let id = "100000";
    for sub in ["image_2", "calib", "denorm", "label_2"] {
        std::fs::create_dir_all(dir.join("validation").join(sub)).unwrap();
    }
    for (sub, ext) in [("image_2", "jpg"), ("calib", "txt"), ("denorm", "txt")] {
        std::fs::copy(src.join(format!("{sub}/{id}.{ext}")), dir.join(format!("validation/{sub}/{id}.{ext}"))).unwrap();
    }
    // The sample's own lines, plus lines that exercise each rule.
    let mut text = std::fs::read_to_string(src.join(format!("label_2/{id}.txt"))).unwrap();
    text.push_str(concat!(
        "truck 1 0 0.5 10 10 50 50 3.0 2.5 9.0 4.0 2.0 30.0 0.2\n",
        "tricyclist 2 1 3.5 10 10 50 50 1.5 1.2 2.5 -3.0 2.0 25.0 0.1\n",
        "motorcyclist 0 0 -0.2 10 10 50 50 1.5 0.8 2.0 -30.0 2.0 25.0 0.1\n",
        "trafficcone 0 0 0.1 10 10 50 50 0.5 0.3 0.3 1.0 2.0 20.0 0.0\n",
        "car 0 0 0.0 0 0 0 0 0.0 0.0 0.0 0.0 0.0 0.0 0.0\n",
    ));
    std::fs::write(dir.join(format!("validation/label_2/{id}.txt")), &text).unwrap();
    let f = plan(&InputSpec { paths: vec![dir.clone()], need_labels: true, ..InputSpec::default() }).unwrap().remove(0).input.unwrap();
    let calib = f.calib.read().unwrap();
    let got = read_ground_truth(f.kind(), f.label.as_deref().unwrap(), &calib, (960, 540), Protocol::Bevheight).unwrap();

    let mut want = Vec::new();
    for line in text.lines() {
        let v: Vec<&str> = line.split_whitespace().collect();
        // rope2kitti.py:13, 113: the class map; other types are dropped.
        let kind = match v[0] {
            "car" | "van" => "Car",
            "truck" | "bus" => "Bus",
            "pedestrian" => "Pedestrian",
            "cyclist" | "motorcyclist" | "tricyclist" => "Cyclist",
            _ => continue,
        };
        let x: Vec<f64> = v[1..].iter().map(|s| s.parse().unwrap()).collect();
        // rope2kitti.py:121-122: float32 position, dropped when the sum < 1e-8.
        let pos = [x[10] as f32, x[11] as f32, x[12] as f32];
        if pos[0] + pos[1] + pos[2] < 1e-8 {
            continue;
        }
        // rope2kitti.py:123-128 (alpha2roty, 98-104): alpha > π folded, ry from it.
        let (mut alpha, mut ry) = (x[2], x[13]);
        if alpha > PI {
            alpha -= 2.0 * PI;
            ry = alpha + f64::from(pos[0].atan2(pos[2]));
            if ry > PI {
                ry -= 2.0 * PI;
            }
            if ry < -PI {
                ry += 2.0 * PI;
            }
        }
        want.push((kind, alpha, ry, x));
    }
    assert_eq!(got.len(), want.len());
    assert!(want.len() >= 10);
    for (g, (kind, alpha, ry, x)) in got.iter().zip(&want) {
        assert_eq!(g.kind, *kind);
        // rope2kitti.py:116-119: every truncation becomes 0.
        assert_eq!(g.truncated, 0.0);
        assert_eq!(g.occluded as f64, x[1]);
        close(g.alpha, *alpha, 1e-12, "alpha");
        close(g.ry, *ry, 1e-6, "ry");
        assert_eq!(g.bbox, [x[3], x[4], x[5], x[6]]);
        assert_eq!((g.dims.h, g.dims.w, g.dims.l), (x[7], x[8], x[9]));
        assert_eq!(g.location, DVec3::new(x[10], x[11], x[12]));
    }
    assert!(want.iter().any(|w| w.0 == "Bus") && want.iter().any(|w| w.1 != w.3[2]), "the folding case is exercised");
}

// ------------------------------------------------------------------ detections

/// Returns, for the camera height of a frame's calibration, the boxes
/// registered for it (the ground truth of that frame as detections).
struct Oracle(HashMap<i64, Vec<Box3d>>);

fn key(calib: &Calib) -> i64 {
    (calib.camera_height() * 1000.0).round() as i64
}

impl FrameDetector for Oracle {
    fn detect(&mut self, _image: &RgbImage, calib: &Calib) -> anyhow::Result<Vec<Box3d>> {
        Ok(self.0.get(&key(calib)).cloned().unwrap_or_default())
    }
    fn describe(&self) -> String {
        "oracle".into()
    }
}

/// Scores on both sides of 0.45 (0.45 itself is left out: the test is `>`),
/// and classes inside and outside BEVHeight's maps.
fn score_and_class(i: usize, kind: &str) -> (f32, String) {
    let score = [0.9, 0.45, 0.46, 0.3, 0.7][i % 5];
    let class = match i % 7 {
        3 => "trailer".to_string(),
        5 => "barrier".to_string(),
        _ => kind.to_lowercase(),
    };
    (score, class)
}

struct Expected {
    kind: &'static str,
    score: f32,
    yaw: f64,
    bottom: DVec3,
    dims: Dims,
}

/// The fields result2kitti.py writes for a box (`result2kitti.py:198-255`,
/// `257-321`): bottom centre through Tr_velo_to_cam (228), h w l (242),
/// ry = π/2 − yaw (226), alpha of the corners (99-121), 2D box the min/max
/// of the eight projected corners clipped to 1920×1080 (155-171), truncation
/// and occlusion 0 (233-234), score; str(round(v, 4)) each (235-245).
fn check_line(line: &str, e: &Expected, r: DMat3, t: DVec3, k: DMat3) {
    let f: Vec<&str> = line.split(' ').collect();
    assert_eq!(f.len(), 16, "{line}");
    assert_eq!(f[0], e.kind);
    assert_eq!((f[1], f[2]), ("0", "0"));
    field(f[3], corner_alpha(r, t, e.bottom, e.dims.l, e.yaw), "alpha");
    let (l, w, h) = (e.dims.l, e.dims.w, e.dims.h);
    let rz = DMat3::from_rotation_z(e.yaw);
    let (mut lo, mut hi) = ([f64::MAX; 2], [f64::MIN; 2]);
    for (sx, sy) in [(1.0, 1.0), (1.0, -1.0), (-1.0, -1.0), (-1.0, 1.0)] {
        for z in [0.0, h] {
            let c = k * (r * (e.bottom + rz * DVec3::new(sx * l / 2.0, sy * w / 2.0, z)) + t);
            let (u, v) = (c.x / c.z, c.y / c.z);
            lo = [lo[0].min(u), lo[1].min(v)];
            hi = [hi[0].max(u), hi[1].max(v)];
        }
    }
    field(f[4], lo[0].max(0.0), "xmin");
    field(f[5], lo[1].max(0.0), "ymin");
    field(f[6], hi[0].min(1920.0), "xmax");
    field(f[7], hi[1].min(1080.0), "ymax");
    field(f[8], h, "h");
    field(f[9], w, "w");
    field(f[10], l, "l");
    let c = r * e.bottom + t;
    field(f[11], c.x, "x");
    field(f[12], c.y, "y");
    field(f[13], c.z, "z");
    field(f[14], FRAC_PI_2 - e.yaw, "ry");
    field(f[15], e.score as f64, "score");
}

fn options(paths: Vec<PathBuf>, out: &Path, protocol: Protocol) -> DetectOptions {
    DetectOptions { pictures: false, protocol, ..cli_support::detect_options(paths, out) }
}

#[test]
fn detections_are_written_as_result2kitti_does_in_both_layouts() {
    let mut boxes = HashMap::new();
    let mut expected: HashMap<(String, String), Vec<Expected>> = HashMap::new();
    let dair_map = |c: &str| match c {
        "car" | "van" | "truck" | "bus" => Some("Car"),
        "pedestrian" => Some("Pedestrian"),
        "bicycle" | "trailer" | "motorcycle" | "cyclist" => Some("Cyclist"),
        _ => None,
    };
    let rope_map = |c: &str| match c {
        "car" | "van" => Some("Car"),
        "truck" | "bus" => Some("Bus"),
        "pedestrian" => Some("Pedestrian"),
        "bicycle" | "trailer" | "motorcycle" | "cyclist" => Some("Cyclist"),
        _ => None,
    };
    let ids = ["100000", "100001", "100002", "100003"];
    // DAIR-V2X-I: the labels' own boxes (virtual-LiDAR frame), yaw = rotation.
    for id in ids {
        let calib = heightformer::camera::read_dair_calib(
            &samples().join(format!("dair/calib/camera_intrinsic/{id}.json")),
            &samples().join(format!("dair/calib/virtuallidar_to_camera/{id}.json")),
        )
        .unwrap();
        let objects = json(&samples().join(format!("dair/label/camera/{id}.json")));
        let mut frame = Vec::new();
        let mut want = Vec::new();
        for (i, o) in objects.as_array().unwrap().iter().enumerate() {
            let dims = Dims { h: num(&o["3d_dimensions"]["h"]), w: num(&o["3d_dimensions"]["w"]), l: num(&o["3d_dimensions"]["l"]) };
            let loc = &o["3d_location"];
            let centre = DVec3::new(num(&loc["x"]), num(&loc["y"]), num(&loc["z"]));
            let (score, class) = score_and_class(i, o["type"].as_str().unwrap());
            let yaw = num(&o["rotation"]);
            if let Some(kind) = dair_map(&class).filter(|_| score > 0.45) {
                want.push(Expected { kind, score, yaw, bottom: centre - DVec3::Z * dims.h / 2.0, dims });
            }
            frame.push(Box3d { center: centre, size: dims, yaw, score, label: class });
        }
        boxes.insert(key(&calib), frame);
        expected.insert(("dair".into(), id.into()), want);
    }
    // Rope3D: the labels as ego-frame boxes; BEVHeight's model yaw for a
    // Rope3D label is π/2 − ry (gen_info_rope3d.py:104).
    for id in ids {
        let calib = heightformer::camera::read_rope3d_calib(
            &rope_dir().join(format!("calib/{id}.txt")),
            &rope_dir().join(format!("denorm/{id}.txt")),
        )
        .unwrap();
        let (r, t) = rope_velo_to_cam(id);
        let labels = read_kitti_labels(&rope_dir().join(format!("label_2/{id}.txt"))).unwrap();
        let frame_g = calib.ground().frame();
        let mut frame = Vec::new();
        let mut want = Vec::new();
        for (i, o) in labels.iter().filter(|o| o.has_box()).enumerate() {
            let (score, class) = score_and_class(i, &o.kind);
            // The box standing on the tilted ground, in the ego frame.
            let yaw_g = frame_g.ground_yaw(o.ry);
            let h_cam = frame_g.ground_to_cam() * DVec3::new(yaw_g.cos(), yaw_g.sin(), 0.0);
            let h_ego = r.transpose() * h_cam;
            let bottom = r.transpose() * (o.location - t);
            frame.push(Box3d {
                center: bottom + DVec3::Z * o.dims.h / 2.0,
                size: o.dims,
                yaw: h_ego.y.atan2(h_ego.x),
                score,
                label: class.clone(),
            });
            if let Some(kind) = rope_map(&class).filter(|_| score > 0.45) {
                want.push(Expected { kind, score, yaw: FRAC_PI_2 - o.ry, bottom, dims: o.dims });
            }
        }
        boxes.insert(key(&calib), frame);
        expected.insert(("rope3d".into(), id.into()), want);
    }

    let out = cli_support::tmp("protocol_detect");
    let opts = options(vec![samples().join("dair"), samples().join("rope3d")], &out, Protocol::Bevheight);
    let s = run(&opts, || Ok(Box::new(Oracle(boxes.clone())))).unwrap();
    assert_eq!((s.frames_ok, s.frames_failed), (8, 0), "{:?}", s.failures);
    let mut lines_checked = 0;
    for ((group, id), want) in &expected {
        let text = std::fs::read_to_string(out.join(group).join(format!("label_2/{id}.txt"))).unwrap();
        let lines: Vec<&str> = text.lines().collect();
        assert_eq!(lines.len(), want.len(), "{group}/{id}");
        let (r, t, k) = if group == "dair" {
            let (r, t) = dair_extrinsic(id);
            (r, t, dair_k(id))
        } else {
            let (r, t) = rope_velo_to_cam(id);
            (r, t, rope_k(id))
        };
        for (line, e) in lines.iter().zip(want) {
            check_line(line, e, r, t, k);
            lines_checked += 1;
        }
    }
    assert!(lines_checked > 30, "{lines_checked}");
    let summary = json(&out.join("summary.json"));
    assert_eq!(summary["protocol"], "bevheight");

    // eval under the same protocol reads them; under the other it refuses.
    let mut eo = EvalOptions {
        pred: out.join("dair"),
        gt: samples().join("dair"),
        format: None,
        ids: None,
        out: Some(out.join("report.json")),
        write_scored: None,
        protocol: Protocol::Bevheight,
        quiet: true,
    };
    // The run summary sits above the per-layout folders; eval finds it there.
    let r = eval::run(&eo).unwrap();
    assert_eq!(
        r.report.ap.iter().map(|a| a.class.as_str()).collect::<Vec<_>>(),
        ["Car", "Car", "Pedestrian", "Pedestrian", "Cyclist", "Cyclist"]
    );
    assert!(r.report.ap[0].ap[1] > 10.0, "{}", r.report);
    eo.protocol = Protocol::Heightformer;
    let e = eval::run(&eo).expect_err("protocol mismatch is refused").to_string();
    assert!(e.contains("--protocol bevheight") && e.contains("summary.json"), "{e}");
}

/// A hand-checked line: a box 20 m ahead of a level camera 5 m above the
/// virtual-LiDAR plane, heading along +x (the camera's viewing direction).
#[test]
fn one_hand_checked_result_line() {
    use heightformer::io::bevheight::{result_line, result_object};
    use heightformer::io::DatasetKind;
    // Camera looking along lidar +x: cam x = −lidar y, cam y = −lidar z, cam z = lidar x.
    let r = DMat3::from_cols(DVec3::new(0.0, 0.0, 1.0), DVec3::new(-1.0, 0.0, 0.0), DVec3::new(0.0, -1.0, 0.0));
    let l2c = glam::DAffine3::from_mat3_translation(r, DVec3::new(0.0, 5.0, 0.0));
    let p = [[1000.0, 0.0, 960.0, 0.0], [0.0, 1000.0, 540.0, 0.0], [0.0, 0.0, 1.0, 0.0]];
    let calib = Calib::new(
        p,
        heightformer::camera::GroundPlane::from_unit_coefficients([0.0, -1.0, 0.0, 5.0]).unwrap(),
        Some(l2c),
        Path::new("hand"),
    )
    .unwrap();
    let b = Box3d { center: DVec3::new(20.0, 0.0, -4.0), size: Dims { l: 4.0, w: 2.0, h: 2.0 }, yaw: 0.0, score: 0.8, label: "car".into() };
    let o = result_object(DatasetKind::DairV2xI, &b, 0.0, &calib).unwrap();
    // Bottom centre (20, 0, −5) → camera (0, 10, 20). Corners: x 18…22, y ±1,
    // z −5…−3 → u = 960 ± 1000·1/z, v = 540 + 1000·(5…3… in camera y 10…8)/z.
    // u: 960 − 1000/18 = 904.4444, 960 + 1000/18 = 1015.5556;
    // v: 540 + 8000/22 = 903.6364 … 540 + 10000/18 = 1095.5556 → clipped 1080.
    // alpha: heading along cam +z → yaw_cam = atan2(−1, 0) = −π/2; minus
    // atan2(0, 20) = 0 → −π/2 → normalised: arctan(tan(−π/2)) = π/2 in
    // floating point (tan(−π/2) is −1.6e16, arctan gives −π/2 exactly); cos ≥ 0.
    let line = result_line(&o);
    assert_eq!(line, "Car 0 0 -1.5708 904.4444 903.6364 1015.5556 1080.0 2.0 2.0 4.0 0.0 10.0 20.0 1.5708 0.8", "{line}");
}

#[test]
fn kitti_frames_are_refused_under_the_bevheight_protocol() {
    let root = cli_support::fixture_root();
    let image = root.join("image_2").join(format!("{}.jpg", cli_support::FIXTURE_ID));
    let mut opts = options(vec![image], &cli_support::tmp("protocol_kitti"), Protocol::Bevheight);
    opts.inputs.calib = Some(root.join(format!("calib/{}.txt", cli_support::FIXTURE_ID)));
    let e = run(&opts, || Ok(Box::new(Oracle(HashMap::new())))).expect_err("refused").to_string();
    assert!(e.contains("--protocol bevheight") && e.contains("KITTI"), "{e}");
}
