//! CenterPoint head: shared conv, one separate head per task (reg, height,
//! dim, rot, vel, heatmap; each a few 3×3 convs). Decoding the outputs into
//! boxes happens on the host after readback ([`crate::post::decode_task`]).

use super::layers::{Conv, ConvFan, Result};
use super::weights::Weights;
use crate::gpu::{Gpu, Recorder, Tensor};
use crate::post::TaskOutputs;

/// One task's convolution stacks, one per output.
type SeparateHead = TaskOutputs<Vec<Conv>>;

pub struct CenterHead {
    shared_conv: Conv,
    tasks: Vec<SeparateHead>,
    /// The first convolution of every output of every task (all read the
    /// shared conv's output), where they run together as one Winograd fan;
    /// the stacks in `tasks` then start at their second convolution.
    first: Option<ConvFan>,
}

impl CenterHead {
    pub fn load(gpu: &Gpu, wt: &Weights) -> Result<CenterHead> {
        // Entry names of each output's stack, per task.
        let mut names = Vec::new();
        for t in 0..wt.config.head.tasks.len() {
            let stack = |name: &str| -> Option<Vec<String>> {
                let p = format!("head.task_heads.{t}.{name}");
                let mut convs = Vec::new();
                loop {
                    let i = convs.len();
                    if wt.has(&format!("{p}.{i}.conv")) {
                        convs.push(format!("{p}.{i}.conv"));
                    } else if wt.has(&format!("{p}.{i}")) {
                        convs.push(format!("{p}.{i}"));
                        break;
                    } else {
                        break;
                    }
                }
                (!convs.is_empty()).then_some(convs)
            };
            let no_heatmap = || super::ModelError::Layer { layer: format!("head.task_heads.{t}"), detail: "has no heatmap head".into() };
            names.push(TaskOutputs {
                reg: stack("reg"),
                height: stack("height"),
                dim: stack("dim"),
                rot: stack("rot"),
                vel: stack("vel"),
                heatmap: stack("heatmap").ok_or_else(no_heatmap)?,
            });
        }
        let firsts: Vec<String> = names.iter().flat_map(|t| t.iter().map(|(_, s)| s[0].clone())).collect();
        let first = ConvFan::load(gpu, wt, &firsts)?;
        let skip = first.is_some() as usize;
        let tasks = names
            .iter()
            .map(|t| t.try_map(|_, stack| stack[skip..].iter().map(|n| Conv::load(gpu, wt, n)).collect::<Result<Vec<_>>>()))
            .collect::<Result<Vec<_>>>()?;
        Ok(CenterHead { shared_conv: Conv::load(gpu, wt, "head.shared_conv.conv")?, tasks, first })
    }

    /// Raw outputs per task, recorded as stages `head.<task>.<out>`.
    pub fn forward(&self, rec: &mut Recorder<'_>, x: &Tensor) -> Result<Vec<TaskOutputs<Tensor>>> {
        let x = self.shared_conv.forward(rec, x, None)?;
        let mut firsts = match &self.first {
            Some(fan) => fan.forward(rec, &x)?.into_iter(),
            None => Vec::new().into_iter(),
        };
        let mut out = Vec::new();
        for (t, task) in self.tasks.iter().enumerate() {
            out.push(task.try_map(|name, convs| {
                let mut y = firsts.next().unwrap_or_else(|| x.clone());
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
