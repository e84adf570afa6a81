//! Stage-by-stage comparison of an engine run with a reference dump
//! (`<dump>.safetensors` from `python -m heightformer_ref.dump`): shape, max
//! absolute error, relative L2 error, cosine similarity, pass or fail.
//!
//! Where the dump comes with a float64 run of the same reference
//! (`dump --float64`, `<dump>.f64.safetensors`), that run is the yardstick:
//! each stage's engine error and the float32 reference's own error are both
//! measured against it, which tells float32 rounding (the engine no worse than
//! float32 PyTorch) from a porting mistake (the engine much worse).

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

/// The engine's error is rounding when it is within this factor of the
/// float32 reference's own error against the float64 run ... Measured at
/// 864×1536 on lavapipe (no fused multiply-add there): float32 rounding put
/// the engine at 1.0–5.1× of float32 PyTorch's error over 207 stages of four
/// runs (HeightFormer r101 and BEVHeight r50, calibrated and plain random
/// weights), while a 1e-4 relative error put into one layer's weights shows
/// as 39–74× at the stages it reaches; 8 lies between the two.
pub const ROUNDING_FACTOR: f64 = 8.0;
/// ... or below this relative L2 error, a few float32 roundings (ε = 1.2e-7),
/// where a ratio of two such tiny errors says nothing.
pub const ROUNDING_FLOOR: f64 = 1e-6;

/// A stage dump's tensors with their values as `T`.
type Tensors<T> = Vec<(String, Vec<usize>, Vec<T>)>;

/// Reads every tensor of a safetensors file of `want` dtype (F32 or F64).
fn read_safetensors<T>(path: &Path, want: safetensors::Dtype, from: fn(&[u8]) -> T) -> Result<Tensors<T>, ModelError> {
    let bytes = std::fs::read(path).map_err(|e| ModelError::Io { path: path.to_path_buf(), detail: e.to_string() })?;
    let st = safetensors::SafeTensors::deserialize(&bytes)
        .map_err(|e| ModelError::Manifest { path: path.to_path_buf(), detail: format!("not a safetensors dump: {e}") })?;
    let width = std::mem::size_of::<T>();
    let mut tensors = Vec::new();
    for (name, view) in st.tensors() {
        if view.dtype() != want {
            return Err(ModelError::Manifest {
                path: path.to_path_buf(),
                detail: format!("stage `{name}` is {:?}, expected {want:?}", view.dtype()),
            });
        }
        tensors.push((name, view.shape().to_vec(), view.data().chunks_exact(width).map(from).collect()));
    }
    Ok(tensors)
}

pub struct Dump {
    pub tensors: Tensors<f32>,
    pub meta: serde_json::Value,
}

impl Dump {
    /// Reads `path` (.safetensors) and the JSON beside it.
    pub fn load(path: &Path) -> Result<Dump, ModelError> {
        let tensors = read_safetensors(path, safetensors::Dtype::F32, |c| f32::from_le_bytes([c[0], c[1], c[2], c[3]]))?;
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

    /// The float64 run the dump's JSON names (`"float64"`, a file beside the
    /// dump), if any.
    pub fn yardstick_path(&self, dump: &Path) -> Option<std::path::PathBuf> {
        let name = self.meta.get("float64")?.as_str()?;
        Some(dump.parent().unwrap_or(Path::new(".")).join(name))
    }
}

/// The reference run in float64 on the same weights, image and calibration.
pub struct Yardstick {
    pub tensors: Tensors<f64>,
}

impl Yardstick {
    pub fn load(path: &Path) -> Result<Yardstick, ModelError> {
        let from = |c: &[u8]| f64::from_le_bytes(c.try_into().expect("8-byte chunk"));
        Ok(Yardstick { tensors: read_safetensors(path, safetensors::Dtype::F64, from)? })
    }

    pub fn get(&self, name: &str) -> Option<(&[usize], &[f64])> {
        self.tensors.iter().find(|t| t.0 == name).map(|t| (t.1.as_slice(), t.2.as_slice()))
    }
}

/// Relative L2 error of `got` against `want` (absolute where `want` is zero).
fn rel_l2(got: impl Iterator<Item = f64>, want: &[f64]) -> f64 {
    let (mut num, mut den) = (0f64, 0f64);
    for (g, &w) in got.zip(want) {
        num += (g - w) * (g - w);
        den += w * w;
    }
    if den > 0.0 {
        (num / den).sqrt()
    } else {
        num.sqrt()
    }
}

/// One stage's errors against the float64 yardstick.
#[derive(Debug, Clone, Copy)]
pub struct Rounding {
    /// Relative L2 error of the engine against float64.
    pub engine: f64,
    /// Relative L2 error of the float32 reference against float64.
    pub reference: f64,
}

impl Rounding {
    /// The engine's error is rounding, not a mistake.
    pub fn pass(&self) -> bool {
        self.engine.is_finite() && self.engine <= (ROUNDING_FACTOR * self.reference).max(ROUNDING_FLOOR)
    }
}

/// The boxes against the float64 run's: the engine's worst deviations
/// (centre, size, yaw, score) within [`ROUNDING_FACTOR`] of the float32
/// reference's own, or within the box tolerances; and float64's set, unless
/// float32 PyTorch's set differs from it too.
pub fn judge_boxes_rounding(d: &mut StageDiff, got: &[Detection], dump: &Dump, exact: &Yardstick) {
    let (Some((_, f32_rows)), Some((_, f64_rows))) = (dump.get(super::stages::BOXES), exact.get(super::stages::BOXES)) else {
        return;
    };
    let exact_rows: Vec<f32> = f64_rows.iter().map(|&v| v as f32).collect();
    let reference: Vec<Detection> = Detection::rows(f32_rows).map(Detection::from_row).collect();
    let (engine, e) = compare_boxes(got, &exact_rows);
    let (own, r) = compare_boxes(&reference, &exact_rows);
    let tol = [BOX_POS_TOL, BOX_POS_TOL, BOX_YAW_TOL, BOX_SCORE_TOL];
    // Where float32 PyTorch itself keeps another set than float64 (a score at
    // the threshold, a tie in NMS, boxes whose outputs overflow), the set is
    // at the mercy of rounding too.
    let n64 = exact_rows.len() / Detection::ROW;
    let set_of = |n: usize, d: &StageDiff| n == n64 && !d.note.starts_with("no engine box");
    let same_set = set_of(got.len(), &engine) || !set_of(reference.len(), &own);
    let within = (0..4).all(|k| e[k] <= tol[k].max(ROUNDING_FACTOR as f32 * r[k]));
    d.pass = same_set && within;
    d.note = format!(
        "vs float64: centre {:.1e} m, size {:.1e} m, yaw {:.1e}, score {:.1e} (f32 ref: {:.1e}, {:.1e}, {:.1e}, {:.1e}){}",
        e[0],
        e[1],
        e[2],
        e[3],
        r[0],
        r[1],
        r[2],
        r[3],
        if same_set { "" } else { "; not the same set" }
    );
}

/// Adds the yardstick's verdict to each stage diff: the stage passes when
/// the engine's error against float64 is within [`ROUNDING_FACTOR`] of the
/// float32 reference's (or under [`ROUNDING_FLOOR`]). A stage the yardstick
/// lacks keeps its float32 verdict and says so.
pub fn judge_rounding(diffs: &mut [StageDiff], cap: &Captured, dump: &Dump, exact: &Yardstick) {
    for d in diffs.iter_mut().filter(|d| d.name != super::stages::BOXES) {
        let (Some((_, got)), Some((_, f32_ref)), Some((shape, f64_ref))) = (cap.get(&d.name), dump.get(&d.name), exact.get(&d.name)) else {
            d.note = format!("{} (no float64 stage)", d.note).trim().to_string();
            continue;
        };
        if squeeze(shape) != squeeze(&d.shape) || got.len() != f64_ref.len() {
            d.pass = false;
            d.note = format!("float64 stage has shape {shape:?}");
            continue;
        }
        let r = Rounding {
            engine: rel_l2(got.iter().map(|&v| v as f64), f64_ref),
            reference: rel_l2(f32_ref.iter().map(|&v| v as f64), f64_ref),
        };
        // A non-finite engine value makes `r.engine` non-finite: no pass.
        d.pass = r.pass();
        d.rounding = Some(r);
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
    /// Errors against the float64 run, where there is one; then `pass` is
    /// its verdict.
    pub rounding: Option<Rounding>,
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
            rounding: None,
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
        rounding: None,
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
                rounding: None,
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
            rounding: None,
        },
        worst,
    )
}

/// The table `heightformer diff` prints; with a float64 yardstick, also each
/// stage's engine and float32-reference errors against it and their ratio.
pub fn render(diffs: &[StageDiff], tol: f64) -> String {
    let yard = diffs.iter().any(|d| d.rounding.is_some());
    let mut s = format!("{:<26} {:>18} {:>11} {:>11} {:>10}", "stage", "shape", "max abs", "rel L2", "cosine");
    if yard {
        s += &format!(" {:>11} {:>11} {:>7}", "engine-f64", "f32ref-f64", "ratio");
    }
    s += "  result\n";
    for d in diffs {
        let shape = format!("{:?}", d.shape);
        s += &format!("{:<26} {:>18} {:>11.3e} {:>11.3e} {:>10.7}", d.name, shape, d.max_abs, d.rel_l2, d.cosine);
        if yard {
            s += &match d.rounding {
                Some(r) => format!(" {:>11.3e} {:>11.3e} {:>7.2}", r.engine, r.reference, r.engine / r.reference),
                None => format!(" {:>11} {:>11} {:>7}", "-", "-", "-"),
            };
        }
        s += &format!(" {} {}\n", if d.pass { "pass" } else { "FAIL" }, d.note);
    }
    if yard {
        s += &format!(
            "pass rule: the engine's relative L2 error against the float64 reference ≤ {ROUNDING_FACTOR}× the float32 reference's own \
             (or ≤ {ROUNDING_FLOOR:.0e}); stages without a float64 value: relative L2 ≤ {tol:.0e} against float32"
        );
    } else {
        s += &format!("tolerances: relative L2 ≤ {tol:.0e} per stage");
    }
    s += &format!("; boxes: same set, centre and size ≤ {BOX_POS_TOL} m, yaw ≤ {BOX_YAW_TOL} rad, score ≤ {BOX_SCORE_TOL}\n");
    s
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A stage whose exact values are 1, 2, …; the float32 reference off by
    /// `r` and the engine by `e` (relative), in the same direction.
    fn case(r: f64, e: f64) -> StageDiff {
        let exact: Vec<f64> = (1..=1000).map(|i| i as f64).collect();
        let off = |k: f64| exact.iter().map(|&v| (v * (1.0 + k)) as f32).collect::<Vec<f32>>();
        let shape = vec![1000];
        let cap = Captured { tensors: vec![("neck".into(), shape.clone(), off(e))], timings: vec![] };
        let dump = Dump { tensors: vec![("neck".into(), shape.clone(), off(r))], meta: serde_json::Value::Null };
        let y = Yardstick { tensors: vec![("neck".into(), shape, exact)] };
        let mut diffs = compare_stages(&cap, &dump, STAGE_TOL);
        judge_rounding(&mut diffs, &cap, &dump, &y);
        diffs.remove(0)
    }

    #[test]
    fn rounding_rule_tells_rounding_from_mistakes() {
        // Engine 6× the float32 reference's error: rounding, even above the
        // float32 tolerance.
        let d = case(1e-3, 6e-3);
        let r = d.rounding.unwrap();
        assert!((r.reference - 1e-3).abs() < 1e-6 && (r.engine - 6e-3).abs() < 1e-6, "{r:?}");
        assert!(d.pass && d.rel_l2 > STAGE_TOL, "{d:?}");
        // 10×: a mistake, though within the float32 tolerance.
        let d = case(1e-6, 1e-5);
        assert!(!d.pass && d.rel_l2 < STAGE_TOL, "{d:?}");
        // Both at a few roundings: the floor decides.
        assert!(case(1e-8, 5e-7).pass);
        assert!(!case(1e-8, 5e-6).pass);
        let table = render(&[case(1e-3, 1.5e-3)], STAGE_TOL);
        assert!(table.contains("engine-f64") && table.contains("1.50"), "{table}");
        // A non-finite engine value fails whatever the reference's error.
        let exact = vec![1.0f64, 2.0];
        let cap = Captured { tensors: vec![("neck".into(), vec![2], vec![1.0, f32::NAN])], timings: vec![] };
        let dump = Dump { tensors: vec![("neck".into(), vec![2], vec![1.0, 2.0])], meta: serde_json::Value::Null };
        let mut diffs = compare_stages(&cap, &dump, STAGE_TOL);
        judge_rounding(&mut diffs, &cap, &dump, &Yardstick { tensors: vec![("neck".into(), vec![2], exact)] });
        assert!(!diffs[0].pass, "{:?}", diffs[0]);
    }
}
