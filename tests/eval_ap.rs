//! AP|R40 on hand-built cases whose values are computed by hand.

use glam::DVec3;
use heightformer::eval::{average_precision, Benchmark, ClassQuery, Difficulty, Frame, Metric};
use heightformer::io::KittiObject;
use heightformer::post::Dims;

fn car(kind: &str, x: f64, z: f64, score: Option<f64>) -> KittiObject {
    KittiObject {
        kind: kind.into(),
        truncated: 0.0,
        occluded: 0,
        alpha: 0.0,
        bbox: [100.0, 100.0, 200.0, 200.0],
        dims: Dims { l: 4.0, w: 1.8, h: 1.5 },
        location: DVec3::new(x, 1.5, z),
        ry: 0.3,
        score,
    }
}

fn query(name: &str) -> ClassQuery {
    ClassQuery { name: name.into(), neighbours: vec![] }
}

/// `n` cars, 10 m apart so that no detection can touch a neighbour.
fn gt_row(n: usize) -> Vec<KittiObject> {
    (0..n).map(|i| car("Car", 10.0 * i as f64, 30.0, None)).collect()
}

/// Exact copies of `gt` as detections with distinct scores.
fn copies(gt: &[KittiObject]) -> Vec<KittiObject> {
    gt.iter().enumerate().map(|(i, g)| KittiObject { score: Some(0.9 - i as f64 / 1000.0), ..g.clone() }).collect()
}

/// The devkit samples recall at 41 points but takes one threshold per true
/// positive at most, so AP reaches 100 only with more than 40 counted
/// ground-truth objects; the tests use 100.
const N: usize = 100;

#[test]
fn perfect_detections_score_100_and_none_score_0() {
    let gt = gt_row(N);
    let frames = [Frame { gt: gt.clone(), det: copies(&gt) }];
    for metric in [Metric::Bev, Metric::ThreeD] {
        for d in Difficulty::ALL {
            let v = average_precision(&frames, &query("car"), d, metric, 0.7);
            assert!((v.ap - 100.0).abs() < 1e-9, "{metric:?} {d:?}: {}", v.ap);
            assert_eq!(v.num_gt, N);
        }
    }
    let empty = [Frame { gt, det: vec![] }];
    let v = average_precision(&empty, &query("car"), Difficulty::Moderate, Metric::ThreeD, 0.7);
    assert_eq!(v.ap, 0.0);
}

#[test]
fn few_ground_truth_objects_cap_ap_like_the_devkit() {
    // 12 perfect detections give 12 thresholds: precision 1 at sample points
    // 0..11 and 0 beyond, so AP = 11/40 = 27.5 %.
    let gt = gt_row(12);
    let v = average_precision(&[Frame { gt: gt.clone(), det: copies(&gt) }], &query("car"), Difficulty::Easy, Metric::Bev, 0.7);
    assert!((v.ap - 27.5).abs() < 1e-9, "{}", v.ap);
}

#[test]
fn small_pr_curve_matches_the_devkit_sampling() {
    // 4 GT; detections by score: TP .9, FP .8, TP .7, TP .6, FP .5; one GT
    // missed. Thresholds at the TP scores [.9, .7, .6] give precision 1,
    // 2/3, 3/4; interpolated [1, 3/4, 3/4, 0, …]; AP = (3/4 + 3/4)/40 = 3.75 %.
    let gt = gt_row(4);
    let far = |x: f64, s: f64| car("Car", x, 80.0, Some(s));
    let hit = |i: usize, s: f64| KittiObject { score: Some(s), ..gt[i].clone() };
    let det = vec![hit(0, 0.9), far(0.0, 0.8), hit(1, 0.7), hit(2, 0.6), far(20.0, 0.5)];
    let v = average_precision(&[Frame { gt, det }], &query("car"), Difficulty::Easy, Metric::ThreeD, 0.5);
    assert!((v.ap - 3.75).abs() < 1e-9, "{}", v.ap);
    assert_eq!(&v.precision[..4], &[1.0, 0.75, 0.75, 0.0]);
}

#[test]
fn alternating_true_and_false_positives() {
    // 40 GT, detections alternate TP, FP, TP, FP, … (40 of each). Every TP
    // is a sampling threshold; at the k-th, precision = (k+1)/(2k+1),
    // already decreasing. AP = Σ_{k=1}^{39} (k+1)/(2k+1) / 40.
    let gt = gt_row(40);
    let mut det = Vec::new();
    for (k, g) in gt.iter().enumerate() {
        let s = 1.0 - k as f64 / 100.0;
        det.push(KittiObject { score: Some(s), ..g.clone() });
        det.push(car("Car", 10.0 * k as f64, 90.0, Some(s - 0.005)));
    }
    let expected: f64 = (1..40).map(|k| (k + 1) as f64 / (2 * k + 1) as f64).sum::<f64>() / 40.0 * 100.0;
    let v = average_precision(&[Frame { gt, det }], &query("car"), Difficulty::Hard, Metric::Bev, 0.7);
    assert!((v.ap - expected).abs() < 1e-9, "{} vs {expected}", v.ap);
}

#[test]
fn iou_threshold_is_strict() {
    let gt = gt_row(N);
    // Each shifted 1 m along its 4 m length (heading (cos ry, −sin ry) in
    // x-z): footprint IoU 3/5 = 0.6.
    let det: Vec<KittiObject> = copies(&gt)
        .into_iter()
        .map(|mut d| {
            d.location.x += 0.3f64.cos();
            d.location.z -= 0.3f64.sin();
            d
        })
        .collect();
    let frames = [Frame { gt, det }];
    let ap = |m, t| average_precision(&frames, &query("car"), Difficulty::Easy, m, t).ap;
    assert!((ap(Metric::Bev, 0.6 - 1e-9) - 100.0).abs() < 1e-9);
    assert_eq!(ap(Metric::Bev, 0.6 + 1e-9), 0.0);
    // Same heights, so the 3D IoU equals the footprint IoU here.
    assert!((ap(Metric::ThreeD, 0.6 - 1e-9) - 100.0).abs() < 1e-9);
    assert_eq!(ap(Metric::ThreeD, 0.6 + 1e-9), 0.0);
}

#[test]
fn difficulty_ignores_small_occluded_and_truncated_ground_truth_without_penalty() {
    let mut small = car("Car", 20.0, 30.0, None);
    small.bbox = [100.0, 100.0, 200.0, 130.0]; // 30 px: moderate, not easy
    let mut occluded = car("Car", 40.0, 30.0, None);
    occluded.occluded = 2; // hard only
    let mut cut = car("Car", 60.0, 30.0, None);
    cut.truncated = 0.4; // hard only
    let mut gt: Vec<KittiObject> = gt_row(N)
        .into_iter()
        .map(|mut g| {
            g.location.z = 60.0;
            g
        })
        .collect();
    gt.extend([small, occluded, cut]);
    let frames = [Frame { det: copies(&gt), gt }];
    let counts: Vec<(usize, f64)> = Difficulty::ALL
        .iter()
        .map(|&d| {
            let v = average_precision(&frames, &query("car"), d, Metric::ThreeD, 0.7);
            (v.num_gt, v.ap)
        })
        .collect();
    // Detections of ignored objects are neither TP nor FP: AP stays 100.
    assert_eq!(counts, vec![(N, 100.0), (N + 1, 100.0), (N + 3, 100.0)]);
}

#[test]
fn detections_of_other_classes_and_small_detections_are_not_false_positives() {
    let gt = gt_row(N);
    let mut tiny = car("Car", 30.0, 80.0, Some(0.99));
    tiny.bbox = [0.0, 0.0, 10.0, 20.0]; // below every min height
    let mut det = copies(&gt);
    det.push(car("Pedestrian", 10.0, 80.0, Some(0.95)));
    det.push(tiny);
    let v = average_precision(&[Frame { gt, det }], &query("car"), Difficulty::Easy, Metric::ThreeD, 0.7);
    assert_eq!(v.ap, 100.0);
}

#[test]
fn dair_benchmark_folds_classes_like_bevheight() {
    // Per frame: a Truck found as Car, a Van found as Bus, a Motorcyclist
    // found as Cyclist, a DontCare region and a traffic cone. N frames.
    let frame = |i: usize| {
        let z = 20.0 + i as f64;
        let gt = vec![
            car("Truck", 0.0, z, None),
            car("Van", 10.0, z, None),
            car("Motorcyclist", 20.0, z, None),
            car("DontCare", 30.0, z, None),
            car("Trafficcone", 40.0, z, None),
        ];
        let s = 0.9 - i as f64 / 1000.0;
        let det = vec![
            KittiObject { kind: "Car".into(), score: Some(s), ..gt[0].clone() },
            KittiObject { kind: "Bus".into(), score: Some(s), ..gt[1].clone() },
            KittiObject { kind: "Cyclist".into(), score: Some(s), ..gt[2].clone() },
            car("Trafficcone", 40.0, z, Some(s)),
        ];
        Frame { gt, det }
    };
    let frames: Vec<Frame> = (0..N).map(frame).collect();
    let report = Benchmark::dair_v2x_i().evaluate(&frames, &[]);
    let row = |class: &str, metric: Metric| report.ap.iter().find(|r| r.class == class && r.metric == metric).unwrap().clone();
    let vehicle = row("Vehicle", Metric::ThreeD);
    assert_eq!(vehicle.iou, 0.5);
    assert_eq!(vehicle.num_gt, [2 * N; 3]);
    assert_eq!(vehicle.ap, [100.0; 3]);
    assert_eq!(row("Cyclist", Metric::Bev).ap, [100.0; 3]);
    assert_eq!(row("Cyclist", Metric::Bev).iou, 0.25);
    let ped = row("Pedestrian", Metric::ThreeD);
    assert_eq!(ped.num_gt, [0, 0, 0]);

    let table = report.to_string();
    assert!(table.contains("Vehicle") && table.contains("100.00") && table.contains("Pedestrian"));
    let json: serde_json::Value = serde_json::from_str(&report.to_json()).unwrap();
    assert_eq!(json["benchmark"], "DAIR-V2X-I");
    assert_eq!(json["ap"][0]["class"], "Vehicle");
    assert_eq!(json["ap"][0]["metric"], "ThreeD");
    assert_eq!(json["ap"][0]["ap"][1], 100.0);
}

/// Up to 40 counted objects perfect detections cannot reach 100: each true
/// positive adds at most one of the 40 recall points and the first sample is
/// skipped, so n objects score 100·(n−1)/40, the `ap_cap` the report states
/// (and marks in its table).
#[test]
fn perfect_detections_of_few_objects_score_the_stated_cap() {
    use heightformer::eval::ap_cap;
    for n in [1usize, 4, 8, 31, 39, 40, 41] {
        let gt = gt_row(n);
        let frames = [Frame { gt: gt.clone(), det: copies(&gt) }];
        let r = average_precision(&frames, &query("Car"), Difficulty::Moderate, Metric::ThreeD, 0.5);
        assert_eq!(r.num_gt, n);
        let want = 100.0 * (n - 1).min(40) as f64 / 40.0;
        assert!((r.ap - want).abs() < 1e-9, "n = {n}: AP {} vs {want}", r.ap);
        assert!((ap_cap(n) - want).abs() < 1e-12);
    }
    let report = Benchmark::dair_v2x_i().evaluate(&[Frame { gt: gt_row(8), det: vec![] }], &[]);
    assert!(report.to_string().contains("* 40 or fewer ground-truth objects"), "{report}");
    assert!(report.to_string().contains("-*") || report.to_string().contains("0.00*"), "{report}");
}

/// The sample frames' ground truth scored as its own detections, under both
/// protocols: every box overlaps itself exactly (the polygon IoU clips
/// coinciding corners without loss), so every AP is the most its object
/// count allows. BEVHeight's evaluator uses second.pytorch's rotated IoU
/// (`evaluators/kitti_utils/rotate_iou.py`, `quadrilateral_intersection`),
/// whose point-in-box tests and strict segment tests in float32 can drop
/// corners that coincide, so there a box against itself may score well below 1.
#[test]
fn ground_truth_scored_as_its_own_detections_reaches_the_cap() {
    use heightformer::cli::frames::{plan, InputSpec};
    use heightformer::io::bevheight::Protocol;
    use heightformer::io::read_ground_truth;
    let samples = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("samples");
    for (layout, protocol, bench) in [
        ("dair", Protocol::Heightformer, Benchmark::dair_v2x_i()),
        ("dair", Protocol::Bevheight, Benchmark::bevheight_dair_v2x_i()),
        ("rope3d", Protocol::Heightformer, Benchmark::rope3d()),
        ("rope3d", Protocol::Bevheight, Benchmark::bevheight_rope3d()),
    ] {
        let planned = plan(&InputSpec { paths: vec![samples.join(layout)], need_labels: true, ..InputSpec::default() }).unwrap();
        let frames: Vec<Frame> = planned
            .iter()
            .map(|p| {
                let f = p.input.as_ref().unwrap();
                let calib = f.calib.read().unwrap();
                let gt = read_ground_truth(f.kind(), f.label.as_deref().unwrap(), &calib, (960, 540), protocol).unwrap();
                Frame { det: copies(&gt), gt }
            })
            .collect();
        let report = bench.evaluate(&frames, &[[0.0, -1.0, 0.0, 7.0]; 4]);
        for row in &report.ap {
            for d in 0..3 {
                assert!(
                    (row.ap[d] - row.ap_cap[d]).abs() < 1e-9,
                    "{layout} {protocol:?} {} {:?} {d}: {} vs cap {}",
                    row.class,
                    row.metric,
                    row.ap[d],
                    row.ap_cap[d]
                );
            }
        }
        assert!(report.ap.iter().any(|r| r.ap[1] > 50.0), "{report}");
    }
}
