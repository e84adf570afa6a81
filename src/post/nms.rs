/// CenterPoint's circle NMS, as the reference runs it per head task: visit
/// centres by descending score (stable on ties), keep one and suppress every
/// other within squared distance ≤ `thresh` of it (CenterPoint compares the
/// squared distance with the unsquared `min_radius`, so configurations carry
/// over unchanged), stop after `max_keep`. Arithmetic in f32, like the
/// reference, so borderline pairs are decided the same way. Returns indices,
/// best first.
pub fn circle_nms(centers: &[[f32; 2]], scores: &[f32], thresh: f32, max_keep: usize) -> Vec<usize> {
    let mut order: Vec<usize> = (0..scores.len()).collect();
    order.sort_by(|&a, &b| scores[b].total_cmp(&scores[a]).then(a.cmp(&b)));
    let mut suppressed = vec![false; scores.len()];
    let mut keep = Vec::new();
    for &i in &order {
        if suppressed[i] {
            continue;
        }
        keep.push(i);
        for (j, s) in suppressed.iter_mut().enumerate() {
            let dx = centers[j][0] - centers[i][0];
            let dy = centers[j][1] - centers[i][1];
            if dx * dx + dy * dy <= thresh {
                *s = true;
            }
        }
    }
    keep.truncate(max_keep);
    keep
}
