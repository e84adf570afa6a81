//! CenterPoint box decoding: a task's head outputs, read back to the host,
//! turned into boxes in the BEV grid's metric frame, then circle NMS.

use serde::Deserialize;

use super::circle_nms;

/// The outputs of one CenterPoint task head, in the reference's head order.
/// `heatmap` is always there; a head trained without an output (e.g. no
/// velocity) leaves it out and decoding reads zeros for it.
#[derive(Debug, Clone)]
pub struct TaskOutputs<T> {
    pub reg: Option<T>,
    pub height: Option<T>,
    pub dim: Option<T>,
    pub rot: Option<T>,
    pub vel: Option<T>,
    pub heatmap: T,
}

impl<T> TaskOutputs<T> {
    /// The output names, in the order the head computes them (and the
    /// reference's `common_heads` then `heatmap`).
    pub const ORDER: [&'static str; 6] = ["reg", "height", "dim", "rot", "vel", "heatmap"];

    /// The present outputs with their names, in head order.
    pub fn iter(&self) -> impl Iterator<Item = (&'static str, &T)> {
        let optional = [&self.reg, &self.height, &self.dim, &self.rot, &self.vel];
        Self::ORDER[..5].iter().zip(optional).filter_map(|(n, o)| o.as_ref().map(|t| (*n, t))).chain([("heatmap", &self.heatmap)])
    }

    /// The same outputs through a fallible conversion (e.g. GPU tensor → host map).
    pub fn try_map<U, E>(&self, mut f: impl FnMut(&'static str, &T) -> Result<U, E>) -> Result<TaskOutputs<U>, E> {
        let mut opt = |n: &'static str, o: &Option<T>| o.as_ref().map(|t| f(n, t)).transpose();
        Ok(TaskOutputs {
            reg: opt("reg", &self.reg)?,
            height: opt("height", &self.height)?,
            dim: opt("dim", &self.dim)?,
            rot: opt("rot", &self.rot)?,
            vel: opt("vel", &self.vel)?,
            heatmap: f("heatmap", &self.heatmap)?,
        })
    }
}

/// Host copy of one head output, [channels, H, W].
#[derive(Debug, Clone, Copy)]
pub struct Map<'a> {
    pub data: &'a [f32],
    pub channels: usize,
    pub hw: (usize, usize),
}

impl Map<'_> {
    fn at(map: Option<&Self>, ch: usize, ind: usize) -> f32 {
        map.map(|m| m.data[ch * m.hw.0 * m.hw.1 + ind]).unwrap_or(0.0)
    }
}

/// The box coder's settings (CenterPoint's `bbox_coder`): the BEV grid's
/// metric frame and the filters applied before NMS.
#[derive(Debug, Clone, Deserialize)]
pub struct Coder {
    pub pc_range: [f64; 6],
    pub voxel_size: [f64; 3],
    pub out_size_factor: f64,
    pub post_center_range: [f64; 6],
    pub max_num: usize,
    pub score_threshold: f64,
}

/// Circle NMS settings: one radius per task, and how many boxes a task keeps.
#[derive(Debug, Clone, Deserialize)]
pub struct Nms {
    pub min_radius: Vec<f64>,
    pub post_max_size: usize,
}

/// One decoded box: x, y, z of the bottom centre, l, w, h, yaw, vx, vy in the
/// BEV grid's frame, its score and global class index (the reference's
/// `boxes` row, [`Detection::ROW`] values).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Detection {
    pub x: f32,
    pub y: f32,
    pub z: f32,
    pub l: f32,
    pub w: f32,
    pub h: f32,
    pub yaw: f32,
    pub vx: f32,
    pub vy: f32,
    pub score: f32,
    pub label: usize,
}

impl Detection {
    /// Values per box in a `boxes` dump row.
    pub const ROW: usize = 11;

    pub fn row(&self) -> [f32; Self::ROW] {
        [self.x, self.y, self.z, self.l, self.w, self.h, self.yaw, self.vx, self.vy, self.score, self.label as f32]
    }

    /// A `boxes` row back as a detection.
    pub fn from_row(r: &[f32]) -> Detection {
        Detection {
            x: r[0],
            y: r[1],
            z: r[2],
            l: r[3],
            w: r[4],
            h: r[5],
            yaw: r[6],
            vx: r[7],
            vy: r[8],
            score: r[9],
            label: r[10] as usize,
        }
    }

    /// The rows of a `boxes` tensor, [N, ROW] flattened.
    pub fn rows(flat: &[f32]) -> impl Iterator<Item = &[f32]> {
        flat.chunks_exact(Self::ROW)
    }
}

/// Indices of the `k` largest values, largest first; ties keep index order.
fn topk(v: &[f32], k: usize) -> Vec<usize> {
    let mut idx: Vec<usize> = (0..v.len()).collect();
    idx.sort_by(|&a, &b| v[b].total_cmp(&v[a]).then(a.cmp(&b)));
    idx.truncate(k);
    idx
}

/// CenterPoint decoding of one task: top-K per class then top-K overall
/// (K = min(max_num, H·W)); centre = cell + reg, scaled to metres; dims =
/// exp(dim); yaw = atan2(sin, cos); kept when the score passes the threshold
/// and the centre lies in the post-centre range; then circle NMS with
/// `nms.min_radius[task]` and the z of the box moved to its bottom. Class
/// indices start at `label_offset` (the classes of the tasks before).
pub fn decode_task(coder: &Coder, nms: &Nms, task: usize, label_offset: usize, maps: &TaskOutputs<Map<'_>>) -> Vec<Detection> {
    let c = coder;
    let heat = &maps.heatmap;
    let (hh, ww) = heat.hw;
    let plane = hh * ww;
    let k = c.max_num.min(plane);
    let mut cand_score = Vec::with_capacity(heat.channels * k);
    let mut cand_ind = Vec::with_capacity(heat.channels * k);
    for cls in 0..heat.channels {
        let s: Vec<f32> = heat.data[cls * plane..(cls + 1) * plane].iter().map(|&x| 1.0 / (1.0 + (-x).exp())).collect();
        for i in topk(&s, k) {
            cand_score.push(s[i]);
            cand_ind.push(i);
        }
    }
    let at = |m: &Option<Map<'_>>, ch: usize, ind: usize| Map::at(m.as_ref(), ch, ind);
    let osf = c.out_size_factor as f32;
    let (lo, hi) = (&c.post_center_range[..3], &c.post_center_range[3..]);
    let mut dets = Vec::new();
    for top in topk(&cand_score, k) {
        let score = cand_score[top];
        let ind = cand_ind[top];
        let (ys, xs) = ((ind / ww) as f32, (ind % ww) as f32);
        let x = (xs + at(&maps.reg, 0, ind)) * osf * c.voxel_size[0] as f32 + c.pc_range[0] as f32;
        let y = (ys + at(&maps.reg, 1, ind)) * osf * c.voxel_size[1] as f32 + c.pc_range[1] as f32;
        let z = at(&maps.height, 0, ind);
        let centre = [x, y, z];
        let inside = (0..3).all(|a| centre[a] >= lo[a] as f32 && centre[a] <= hi[a] as f32);
        if !inside || score <= c.score_threshold as f32 {
            continue;
        }
        dets.push(Detection {
            x,
            y,
            z,
            l: at(&maps.dim, 0, ind).exp(),
            w: at(&maps.dim, 1, ind).exp(),
            h: at(&maps.dim, 2, ind).exp(),
            yaw: at(&maps.rot, 0, ind).atan2(at(&maps.rot, 1, ind)),
            vx: at(&maps.vel, 0, ind),
            vy: at(&maps.vel, 1, ind),
            score,
            label: label_offset + top / k,
        });
    }
    let centers: Vec<[f32; 2]> = dets.iter().map(|d| [d.x, d.y]).collect();
    let scores: Vec<f32> = dets.iter().map(|d| d.score).collect();
    let keep = circle_nms(&centers, &scores, nms.min_radius[task] as f32, nms.post_max_size);
    keep.into_iter()
        .map(|i| {
            let mut d = dets[i];
            d.z -= d.h * 0.5;
            d
        })
        .collect()
}

#[cfg(test)]
mod tests {
    use super::*;

    fn coder() -> (Coder, Nms) {
        let c = Coder {
            pc_range: [0.0, -10.0, -5.0, 20.0, 10.0, 3.0],
            voxel_size: [0.5, 0.5, 8.0],
            out_size_factor: 4.0,
            post_center_range: [0.0, -10.0, -10.0, 20.0, 10.0, 10.0],
            max_num: 5,
            score_threshold: 0.1,
        };
        (c, Nms { min_radius: vec![4.0], post_max_size: 10 })
    }

    /// A 2-class 4×4 task with one hot cell, decoded by hand.
    #[test]
    fn one_peak_decodes_to_the_hand_computed_box() {
        let (c, n) = coder();
        let hw = (4, 4);
        let mut heat = vec![-10.0f32; 2 * 16];
        heat[16 + 2 * 4 + 1] = 2.0; // class 1, row 2, column 1
        let reg: Vec<f32> = [vec![0.25; 16], vec![0.5; 16]].concat();
        let height = vec![1.5f32; 16];
        let dim: Vec<f32> = [vec![4f32.ln(); 16], vec![2f32.ln(); 16], vec![1.0f32.ln(); 16]].concat();
        let rot: Vec<f32> = [vec![1.0f32; 16], vec![0.0; 16]].concat();
        let map = |data, channels| Map { data, channels, hw };
        let maps = TaskOutputs {
            reg: Some(map(&reg, 2)),
            height: Some(map(&height, 1)),
            dim: Some(map(&dim, 3)),
            rot: Some(map(&rot, 2)),
            vel: None,
            heatmap: map(&heat, 2),
        };
        let d = decode_task(&c, &n, 0, 3, &maps);
        assert_eq!(d.len(), 1, "{d:?}");
        let d = d[0];
        // x = (1 + 0.25)·4·0.5 + 0 = 2.5; y = (2 + 0.5)·4·0.5 − 10 = −5
        assert!((d.x - 2.5).abs() < 1e-6 && (d.y + 5.0).abs() < 1e-6, "{d:?}");
        assert!((d.l - 4.0).abs() < 1e-5 && (d.w - 2.0).abs() < 1e-5 && (d.h - 1.0).abs() < 1e-5);
        assert!((d.z - 1.0).abs() < 1e-6, "bottom = 1.5 − h/2");
        assert!((d.yaw - std::f32::consts::FRAC_PI_2).abs() < 1e-6);
        assert_eq!((d.vx, d.vy, d.label), (0.0, 0.0, 4));
        assert!((d.score - 1.0 / (1.0 + (-2.0f32).exp())).abs() < 1e-6);
        assert_eq!(Detection::rows(&d.row()).map(Detection::from_row).collect::<Vec<_>>(), [d]);
    }

    #[test]
    fn outputs_iterate_in_head_order_and_map() {
        let t = TaskOutputs { reg: Some(1), height: None, dim: Some(3), rot: None, vel: None, heatmap: 6 };
        let names: Vec<_> = t.iter().map(|(n, v)| (n, *v)).collect();
        assert_eq!(names, [("reg", 1), ("dim", 3), ("heatmap", 6)]);
        let doubled: TaskOutputs<i32> = t.try_map(|_, v| Ok::<_, ()>(v * 2)).unwrap();
        assert_eq!((doubled.reg, doubled.dim, doubled.heatmap), (Some(2), Some(6), 12));
    }
}
