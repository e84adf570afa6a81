//! Stage-by-stage comparison of an engine run with a reference dump
//! (`<dump>.safetensors` from `python -m heightformer_ref.dump`): shape, max
//! absolute error, relative L2 error, cosine similarity, pass or fail.

use std::path::Path;

use super::ModelError;
use crate::gpu::Captured;
use crate::post::Detection;

/// Relative L2 error every f32 stage must meet.
pub const STAGE_TOL: f64 = 1e-4;

/// Final boxes: the same set, centres and sizes within 1 cm, yaw within 1e-3
/// rad, scores within 1e-4.
pub const BOX_POS_TOL: f32 = 0.01;
pub const BOX_YAW_TOL: f32 = 1e-3;
pub const BOX_SCORE_TOL: f32 = 1e-4;

pub struct Dump {
    pub tensors: Vec<(String, Vec<usize>, Vec<f32>)>,
    pub meta: serde_json::Value,
}

impl Dump {
    /// Reads `path` (.safetensors) and the JSON beside it.
    pub fn load(path: &Path) -> Result<Dump, ModelError> {
        let io = |p: &Path, e: std::io::Error| ModelError::Io { path: p.to_path_buf(), detail: e.to_string() };
        let bytes = std::fs::read(path).map_err(|e| io(path, e))?;
        let st = safetensors::SafeTensors::deserialize(&bytes)
            .map_err(|e| ModelError::Manifest { path: path.to_path_buf(), detail: format!("not a safetensors dump: {e}") })?;
        let mut tensors = Vec::new();
        for (name, view) in st.tensors() {
            if view.dtype() != safetensors::Dtype::F32 {
                return Err(ModelError::Manifest {
                    path: path.to_path_buf(),
                    detail: format!("stage `{name}` is {:?}, expected f32", view.dtype()),
                });
            }
            let data = view.data().chunks_exact(4).map(|c| f32::from_le_bytes([c[0], c[1], c[2], c[3]])).collect();
            tensors.push((name, view.shape().to_vec(), data));
        }
        let jpath = path.with_extension("json");
        let meta = match std::fs::read(&jpath) {
            Ok(b) => {
                serde_json::from_slice(&b).map_err(|e| ModelError::Manifest { path: jpath.clone(), detail: format!("not JSON: {e}") })?
            }
            Err(_) => serde_json::Value::Null,
        };
        Ok(Dump { tensors, meta })
    }

    pub fn get(&self, name: &str) -> Option<(&[usize], &[f32])> {
        self.tensors.iter().find(|t| t.0 == name).map(|t| (t.1.as_slice(), t.2.as_slice()))
    }
}

#[derive(Debug, Clone)]
pub struct StageDiff {
    pub name: String,
    pub shape: Vec<usize>,
    pub max_abs: f64,
    pub rel_l2: f64,
    pub cosine: f64,
    pub pass: bool,
    pub note: String,
}

fn squeeze(s: &[usize]) -> Vec<usize> {
    let mut v: Vec<usize> = s.to_vec();
    while v.len() > 1 && v[0] == 1 {
        v.remove(0);
    }
    v
}

pub fn compare_tensor(name: &str, got_shape: &[usize], got: &[f32], want_shape: &[usize], want: &[f32], tol: f64) -> StageDiff {
    if squeeze(got_shape) != squeeze(want_shape) {
        return StageDiff {
            name: name.into(),
            shape: want_shape.to_vec(),
            max_abs: f64::NAN,
            rel_l2: f64::NAN,
            cosine: f64::NAN,
            pass: false,
            note: format!("shape {got_shape:?} vs reference {want_shape:?}"),
        };
    }
    let (mut num, mut den, mut dot, mut gg, mut max_abs) = (0f64, 0f64, 0f64, 0f64, 0f64);
    let mut finite = true;
    for (&g, &w) in got.iter().zip(want) {
        finite &= g.is_finite();
        let (g, w) = (g as f64, w as f64);
        num += (g - w) * (g - w);
        den += w * w;
        dot += g * w;
        gg += g * g;
        max_abs = max_abs.max((g - w).abs());
    }
    let rel_l2 = if den > 0.0 { (num / den).sqrt() } else { num.sqrt() };
    let cosine = if den > 0.0 && gg > 0.0 {
        dot / (den.sqrt() * gg.sqrt())
    } else if den == gg {
        1.0
    } else {
        0.0
    };
    StageDiff {
        name: name.into(),
        shape: want_shape.to_vec(),
        max_abs,
        rel_l2,
        cosine,
        pass: finite && rel_l2 <= tol,
        note: if finite { String::new() } else { "non-finite values".into() },
    }
}

/// Every reference stage against the engine's capture (boxes excluded; see
/// [`compare_boxes`]). A stage the engine did not produce fails.
pub fn compare_stages(cap: &Captured, dump: &Dump, tol: f64) -> Vec<StageDiff> {
    // In pipeline order: the engine's capture order, then anything it lacks.
    let rank = |n: &str| cap.tensors.iter().position(|t| t.0 == n).unwrap_or(usize::MAX);
    let mut refs: Vec<&(String, Vec<usize>, Vec<f32>)> = dump.tensors.iter().collect();
    refs.sort_by_key(|t| rank(&t.0));
    refs.into_iter()
        .filter(|(n, _, _)| n != super::stages::BOXES)
        .map(|(name, shape, want)| match cap.get(name) {
            Some((gs, got)) => compare_tensor(name, gs, got, shape, want, tol),
            None => StageDiff {
                name: name.clone(),
                shape: shape.clone(),
                max_abs: f64::NAN,
                rel_l2: f64::NAN,
                cosine: f64::NAN,
                pass: false,
                note: "not produced by the engine".into(),
            },
        })
        .collect()
}

/// The boxes as sets: every reference box has an engine box of the same class
/// within the tolerances, and the counts agree. Returns the worst deviations
/// and a failure note, if any.
pub fn compare_boxes(got: &[Detection], want: &[f32]) -> (StageDiff, [f32; 4]) {
    let rows: Vec<&[f32]> = Detection::rows(want).collect();
    let mut worst = [0f32; 4];
    let mut note = String::new();
    if rows.len() != got.len() {
        note = format!("{} boxes, reference has {}", got.len(), rows.len());
    }
    let mut used = vec![false; got.len()];
    for r in &rows {
        let best = got
            .iter()
            .enumerate()
            .filter(|(i, d)| !used[*i] && d.label as f32 == r[10])
            .map(|(i, d)| (i, ((d.x - r[0]).powi(2) + (d.y - r[1]).powi(2) + (d.z - r[2]).powi(2)).sqrt()))
            .min_by(|a, b| a.1.total_cmp(&b.1));
        match best {
            Some((i, dist)) => {
                used[i] = true;
                let d = &got[i];
                let size = (d.l - r[3]).abs().max((d.w - r[4]).abs()).max((d.h - r[5]).abs());
                let dyaw = (d.yaw - r[6]).abs();
                let dyaw = dyaw.min((2.0 * std::f32::consts::PI - dyaw).abs());
                let m = [dist, size, dyaw, (d.score - r[9]).abs()];
                for k in 0..4 {
                    worst[k] = worst[k].max(m[k]);
                }
            }
            None => note = format!("no engine box of class {} near ({:.2}, {:.2})", r[10], r[0], r[1]),
        }
    }
    let pass =
        note.is_empty() && worst[0] <= BOX_POS_TOL && worst[1] <= BOX_POS_TOL && worst[2] <= BOX_YAW_TOL && worst[3] <= BOX_SCORE_TOL;
    if note.is_empty() && !pass {
        note = format!("centre {:.2e} m, size {:.2e} m, yaw {:.2e} rad, score {:.2e}", worst[0], worst[1], worst[2], worst[3]);
    }
    (
        StageDiff {
            name: super::stages::BOXES.into(),
            shape: vec![rows.len(), Detection::ROW],
            max_abs: worst.iter().fold(0f32, |a, &b| a.max(b)) as f64,
            rel_l2: f64::NAN,
            cosine: f64::NAN,
            pass,
            note,
        },
        worst,
    )
}

/// The table `heightformer diff` prints.
pub fn render(diffs: &[StageDiff], tol: f64) -> String {
    let mut s = format!("{:<26} {:>18} {:>11} {:>11} {:>10}  {}\n", "stage", "shape", "max abs", "rel L2", "cosine", "result");
    for d in diffs {
        let shape = format!("{:?}", d.shape);
        s += &format!(
            "{:<26} {:>18} {:>11.3e} {:>11.3e} {:>10.7} {} {}\n",
            d.name,
            shape,
            d.max_abs,
            d.rel_l2,
            d.cosine,
            if d.pass { "pass" } else { "FAIL" },
            d.note
        );
    }
    s += &format!("tolerances: relative L2 ≤ {tol:.0e} per stage; boxes: same set, centre and size ≤ {BOX_POS_TOL} m, yaw ≤ {BOX_YAW_TOL} rad, score ≤ {BOX_SCORE_TOL}\n");
    s
}
