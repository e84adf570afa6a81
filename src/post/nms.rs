use super::Box3d;

/// CenterPoint's circle NMS on CPU: visit boxes by descending score, keep a
/// box unless an already kept box of the same label has its centre within
/// `dist_sq_threshold` **squared** metres in the ground plane, stop after
/// `max_keep` boxes. Returns indices into `boxes`, best first.
///
/// The threshold is compared with the squared distance, exactly as
/// CenterPoint/BEVHeight do (their `min_radius` is used unsquared), so
/// configurations carry over unchanged.
pub fn circle_nms(boxes: &[Box3d], dist_sq_threshold: f64, max_keep: usize) -> Vec<usize> {
    let mut order: Vec<usize> = (0..boxes.len()).collect();
    // NaN scores sort last instead of poisoning the comparison.
    order.sort_by(|&a, &b| {
        let (sa, sb) = (boxes[a].score, boxes[b].score);
        sb.partial_cmp(&sa)
            .unwrap_or_else(|| sa.is_nan().cmp(&sb.is_nan()))
    });
    let mut kept: Vec<usize> = Vec::new();
    for i in order {
        if kept.len() >= max_keep {
            break;
        }
        let c = boxes[i].center.truncate();
        let suppressed = kept.iter().any(|&k| {
            boxes[k].label == boxes[i].label
                && boxes[k].center.truncate().distance_squared(c) <= dist_sq_threshold
        });
        if !suppressed {
            kept.push(i);
        }
    }
    kept
}
