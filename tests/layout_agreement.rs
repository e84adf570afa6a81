//! One scene, one answer: the shipped model on the four sample scenes, each
//! given in the DAIR-V2X-I layout and in the Rope3D layout (the same pixels,
//! the same camera; `samples/README.md`).
//!
//! The model measures heights from the virtual-LiDAR plane 2 m above the road
//! (its manifest's `height_reference`), so a Rope3D frame is lifted into the
//! plane 2 m above its denorm road. What then still differs between the two
//! layouts is where the BEV grid lies: DAIR-V2X-I's ego frame is the virtual
//! LiDAR's (axes of the world), Rope3D's is the ground frame under the camera
//! (x along the view), turned by the camera's yaw. The test shows that this
//! is the whole difference — the DAIR-V2X-I frame given the Rope3D frame's
//! ego axes reproduces the Rope3D detections to float precision — and that
//! the gap it causes stays within the grid's resolution.

use std::path::{Path, PathBuf};
use std::sync::Arc;

use heightformer::camera::{read_dair_calib, read_rope3d_calib, Calib};
use heightformer::eval::agreement::{compare_through_ground_truth, match_boxes, quantile, CameraBox};
use heightformer::gpu::{Gpu, GpuOptions};
use heightformer::io::read_dair_labels;
use heightformer::model::Detector;

fn root() -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR"))
}

fn ci() -> bool {
    std::env::var("CI").is_ok_and(|v| v == "true" || v == "1")
}

fn detect(det: &mut Detector, image: &Path, calib: &Calib) -> Vec<CameraBox> {
    let img = image::open(image).unwrap().to_rgb8();
    det.detect(&img, calib).unwrap().iter().filter(|b| b.score >= 0.3).map(|b| CameraBox::from_ego(b, calib)).collect()
}

#[test]
fn both_layouts_of_a_scene_give_the_same_boxes_up_to_the_grid_placement() {
    let gpu = match Gpu::new(&GpuOptions::from_env()) {
        Ok(g) => Arc::new(g),
        Err(e) if ci() => panic!("CI=true and no GPU adapter: {e}"),
        Err(e) => return eprintln!("skipping GPU test: {e}"),
    };
    let mut det = Detector::load(&gpu, &root().join("weights/heightformer-tiny-synth")).unwrap();
    let reference = det.config().height_reference;
    let (d, r) = (root().join("samples/dair"), root().join("samples/rope3d/validation"));
    let (mut centre, mut size, mut axis) = (Vec::new(), Vec::new(), Vec::new());
    for id in ["100000", "100001", "100002", "100003"] {
        let ext = d.join(format!("calib/virtuallidar_to_camera/{id}.json"));
        let dair = read_dair_calib(&d.join(format!("calib/camera_intrinsic/{id}.json")), &ext).unwrap();
        let rope = read_rope3d_calib(&r.join(format!("calib/{id}.txt")), &r.join(format!("denorm/{id}.txt"))).unwrap();
        // The Rope3D frame in the model's plane is the DAIR frame's plane.
        let lifted = rope.in_reference(&reference).unwrap();
        let (a, b) = (lifted.ground().coefficients(), dair.ground().coefficients());
        for i in 0..4 {
            assert!((a[i] - b[i]).abs() < 1e-6, "{id}: plane {a:?} vs {b:?}");
        }

        let image = d.join(format!("image/{id}.jpg"));
        let on_dair = detect(&mut det, &image, &dair);
        let on_rope = detect(&mut det, &r.join(format!("image_2/{id}.jpg")), &rope);
        // The DAIR frame with the Rope3D frame's ego axes: the same grid.
        let regridded = dair.clone().with_lidar_to_cam(lifted.ego_to_cam(), &ext).unwrap();
        let on_regridded = detect(&mut det, &image, &regridded);
        assert_eq!(on_regridded.len(), on_rope.len(), "{id}");
        let same = match_boxes(&on_regridded, &on_rope, 0.05);
        assert_eq!(same.len(), on_rope.len(), "{id}: every box found again");
        for g in &same {
            // P2 text carries 6 decimals, the DAIR JSON all of them.
            assert!(g.centre < 2e-3 && g.size < 2e-3 && g.heading < 2e-3, "{id}: {g:?}");
        }

        let gt: Vec<CameraBox> = read_dair_labels(&d.join(format!("label/camera/{id}.json")))
            .unwrap()
            .iter()
            .map(|o| CameraBox::from_ego(&o.to_box(), &dair))
            .collect();
        for g in compare_through_ground_truth(&gt, &on_dair, &on_rope, 2.0) {
            centre.push(g.centre);
            size.push(g.size);
            axis.push(g.axis);
        }
    }
    // The grid: 0.8 m pooling cells, 1.6 m head cells (the shipped config).
    let n = centre.len();
    eprintln!(
        "{n} objects found in both layouts: centre median {:.3} m, 90% {:.3}; size median {:.3}; heading axis median {:.3} rad",
        quantile(&centre, 0.5),
        quantile(&centre, 0.9),
        quantile(&size, 0.5),
        quantile(&axis, 0.5)
    );
    assert!(n >= 40, "{n}");
    assert!(quantile(&centre, 0.5) <= 0.8, "median centre gap beyond one pooling cell");
    assert!(quantile(&centre, 0.9) <= 1.6, "90% of centre gaps beyond one head cell");
    assert!(quantile(&size, 0.5) <= 0.2);
    assert!(quantile(&axis, 0.5) <= 0.15);
}
