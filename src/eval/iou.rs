//! Exact overlap of rotated boxes: convex polygon clipping
//! (Sutherland–Hodgman) in the ground plane, times the vertical overlap.

use glam::DVec2;

/// Signed area (shoelace); positive for counter-clockwise vertices.
pub fn polygon_area(p: &[DVec2]) -> f64 {
    let n = p.len();
    (0..n).map(|i| p[i].perp_dot(p[(i + 1) % n])).sum::<f64>() / 2.0
}

fn ccw(p: &[DVec2]) -> Vec<DVec2> {
    let mut v = p.to_vec();
    if polygon_area(&v) < 0.0 {
        v.reverse();
    }
    v
}

/// Intersection of two convex polygons (any orientation). Sutherland–Hodgman:
/// clip `subject` successively by each edge's inner half-plane of `clip`.
pub fn convex_intersection(subject: &[DVec2], clip: &[DVec2]) -> Vec<DVec2> {
    let clip = ccw(clip);
    let mut out = ccw(subject);
    for i in 0..clip.len() {
        if out.is_empty() {
            break;
        }
        let (a, b) = (clip[i], clip[(i + 1) % clip.len()]);
        let edge = b - a;
        // Inside = left of a→b (or on it) for a counter-clockwise clip polygon.
        let side = |p: DVec2| edge.perp_dot(p - a);
        let input = std::mem::take(&mut out);
        for j in 0..input.len() {
            let (p, q) = (input[j], input[(j + 1) % input.len()]);
            let (sp, sq) = (side(p), side(q));
            if sp >= 0.0 {
                out.push(p);
            }
            if (sp >= 0.0) != (sq >= 0.0) {
                let t = sp / (sp - sq);
                out.push(p + (q - p) * t);
            }
        }
    }
    out
}

/// A rectangle in the ground plane: centre, length along `angle`, width across.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct RotatedRect {
    pub center: DVec2,
    pub length: f64,
    pub width: f64,
    pub angle: f64,
}

impl RotatedRect {
    pub fn corners(&self) -> [DVec2; 4] {
        let f = DVec2::from_angle(self.angle) * (self.length / 2.0);
        let s = f.perp().normalize_or_zero() * (self.width / 2.0);
        let c = self.center;
        [c + f + s, c - f + s, c - f - s, c + f - s]
    }

    pub fn area(&self) -> f64 {
        self.length * self.width
    }
}

/// Area of the intersection of two rotated rectangles.
pub fn rect_overlap(a: &RotatedRect, b: &RotatedRect) -> f64 {
    if a.area() <= 0.0 || b.area() <= 0.0 {
        return 0.0;
    }
    // Circumscribed circles apart → no overlap, without clipping.
    let ra = a.length.hypot(a.width) / 2.0;
    let rb = b.length.hypot(b.width) / 2.0;
    if a.center.distance(b.center) > ra + rb {
        return 0.0;
    }
    polygon_area(&convex_intersection(&a.corners(), &b.corners())).abs()
}

/// Bird's-eye-view IoU of two rotated rectangles.
pub fn bev_iou(a: &RotatedRect, b: &RotatedRect) -> f64 {
    let inter = rect_overlap(a, b);
    let union = a.area() + b.area() - inter;
    if union <= 0.0 {
        0.0
    } else {
        inter / union
    }
}

/// A box as the evaluation sees it: a ground-plane rectangle plus a
/// vertical extent [bottom, bottom + height] along the up axis.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct EvalBox {
    pub footprint: RotatedRect,
    pub bottom: f64,
    pub height: f64,
}

impl EvalBox {
    pub fn volume(&self) -> f64 {
        self.footprint.area() * self.height
    }
}

/// 3D IoU: footprint overlap area × overlap of the vertical extents.
pub fn iou_3d(a: &EvalBox, b: &EvalBox) -> f64 {
    let dz = (a.bottom + a.height).min(b.bottom + b.height) - a.bottom.max(b.bottom);
    if dz <= 0.0 {
        return 0.0;
    }
    let inter = rect_overlap(&a.footprint, &b.footprint) * dz;
    let union = a.volume() + b.volume() - inter;
    if union <= 0.0 {
        0.0
    } else {
        inter / union
    }
}

/// IoU of two image boxes [left, top, right, bottom]; 0 for empty boxes.
pub fn image_iou(a: &[f64; 4], b: &[f64; 4]) -> f64 {
    let iw = a[2].min(b[2]) - a[0].max(b[0]);
    let ih = a[3].min(b[3]) - a[1].max(b[1]);
    if iw <= 0.0 || ih <= 0.0 {
        return 0.0;
    }
    let area = |r: &[f64; 4]| (r[2] - r[0]) * (r[3] - r[1]);
    let inter = iw * ih;
    inter / (area(a) + area(b) - inter)
}
