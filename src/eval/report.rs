use std::fmt;
use std::path::Path;

use serde::Serialize;

use super::ap::Metric;
use super::rope::Similarity;
use crate::io::{write_atomic, LabelError};

/// AP|R40 of one class, metric and IoU threshold, at easy / moderate / hard.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct ApRow {
    pub class: String,
    pub metric: Metric,
    pub iou: f64,
    /// Percent, [easy, moderate, hard].
    pub ap: [f64; 3],
    /// Counted ground-truth objects, [easy, moderate, hard].
    pub num_gt: [usize; 3],
}

/// Rope3D similarities and the Rope score for one class and IoU threshold.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct RopeRow {
    pub class: String,
    pub iou: f64,
    pub similarity: Similarity,
    /// Mean of ACS, AOS, AAS, AGS, in [0, 1].
    pub s: f64,
    /// (8·AP3D + 2·S)/10 in percent, with AP3D at [easy, moderate, hard].
    pub score: [f64; 3],
}

/// The result of one evaluation: printable as a table, serialisable as JSON.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct Report {
    pub benchmark: String,
    pub frames: usize,
    pub ap: Vec<ApRow>,
    pub rope: Vec<RopeRow>,
}

impl Report {
    pub fn to_json(&self) -> String {
        // A tree of plain numbers and strings always serialises.
        serde_json::to_string_pretty(self).unwrap_or_default()
    }

    pub fn write_json(&self, path: &Path) -> Result<(), LabelError> {
        write_atomic(path, self.to_json().as_bytes())
    }
}

fn cell(ap: f64, num_gt: usize) -> String {
    // No counted ground truth: AP is undefined, not zero.
    if num_gt == 0 {
        "-".into()
    } else {
        format!("{ap:.2}")
    }
}

impl fmt::Display for Report {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        writeln!(f, "{} — AP|R40 (%), {} frames", self.benchmark, self.frames)?;
        writeln!(
            f,
            "{:<12} {:>6} {:>5} {:>8} {:>8} {:>8}   {:>6}",
            "class", "metric", "IoU", "easy", "mod", "hard", "GT(m)"
        )?;
        for r in &self.ap {
            writeln!(
                f,
                "{:<12} {:>6} {:>5.2} {:>8} {:>8} {:>8}   {:>6}",
                r.class,
                r.metric.name(),
                r.iou,
                cell(r.ap[0], r.num_gt[0]),
                cell(r.ap[1], r.num_gt[1]),
                cell(r.ap[2], r.num_gt[2]),
                r.num_gt[1]
            )?;
        }
        if !self.rope.is_empty() {
            writeln!(f)?;
            writeln!(
                f,
                "{:<12} {:>5} {:>6} {:>6} {:>6} {:>6} {:>6} {:>7} {:>8} {:>8} {:>8}",
                "class",
                "IoU",
                "ACS",
                "AOS",
                "AAS",
                "AGS",
                "S",
                "matched",
                "Rope(e)",
                "Rope(m)",
                "Rope(h)"
            )?;
            for r in &self.rope {
                let s = &r.similarity;
                writeln!(
                    f,
                    "{:<12} {:>5.2} {:>6.3} {:>6.3} {:>6.3} {:>6.3} {:>6.3} {:>7} {:>8.2} {:>8.2} {:>8.2}",
                    r.class, r.iou, s.acs, s.aos, s.aas, s.ags, r.s, s.matched, r.score[0], r.score[1], r.score[2]
                )?;
            }
        }
        Ok(())
    }
}
