//! CenterPoint head: shared conv, one separate head per task (reg, height,
//! dim, rot, vel, heatmap; each a few 3×3 convs). Decoding the outputs into
//! boxes happens on the host after readback ([`crate::post::decode_task`]).

use super::layers::{Conv, Result};
use super::weights::Weights;
use crate::gpu::{Gpu, Recorder, Tensor};
use crate::post::TaskOutputs;

/// One task's convolution stacks, one per output.
type SeparateHead = TaskOutputs<Vec<Conv>>;

pub struct CenterHead {
    shared_conv: Conv,
    tasks: Vec<SeparateHead>,
}

impl CenterHead {
    pub fn load(gpu: &Gpu, wt: &Weights) -> Result<CenterHead> {
        let mut tasks = Vec::new();
        for t in 0..wt.config.head.tasks.len() {
            let load = |name: &str| -> Result<Option<Vec<Conv>>> {
                let p = format!("head.task_heads.{t}.{name}");
                let mut convs = Vec::new();
                loop {
                    let i = convs.len();
                    if wt.has(&format!("{p}.{i}.conv")) {
                        convs.push(Conv::load(gpu, wt, &format!("{p}.{i}.conv"))?);
                    } else if wt.has(&format!("{p}.{i}")) {
                        convs.push(Conv::load(gpu, wt, &format!("{p}.{i}"))?);
                        break;
                    } else {
                        break;
                    }
                }
                Ok((!convs.is_empty()).then_some(convs))
            };
            let no_heatmap = || super::ModelError::Layer { layer: format!("head.task_heads.{t}"), detail: "has no heatmap head".into() };
            tasks.push(SeparateHead {
                reg: load("reg")?,
                height: load("height")?,
                dim: load("dim")?,
                rot: load("rot")?,
                vel: load("vel")?,
                heatmap: load("heatmap")?.ok_or_else(no_heatmap)?,
            });
        }
        Ok(CenterHead { shared_conv: Conv::load(gpu, wt, "head.shared_conv.conv")?, tasks })
    }

    /// Raw outputs per task, recorded as stages `head.<task>.<out>`.
    pub fn forward(&self, rec: &mut Recorder<'_>, x: &Tensor) -> Result<Vec<TaskOutputs<Tensor>>> {
        let x = self.shared_conv.forward(rec, x, None)?;
        let mut out = Vec::new();
        for (t, task) in self.tasks.iter().enumerate() {
            out.push(task.try_map(|name, convs| {
                let mut y = x.clone();
                for c in convs {
                    y = c.forward(rec, &y, None)?;
                }
                rec.stage(&super::stages::head(t, name), &y);
                Ok::<_, super::ModelError>(y)
            })?);
        }
        Ok(out)
    }
}
