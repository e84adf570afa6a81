//! The network, built from a weights manifest, reading top-down like the
//! paper's figure:
//!
//! ```text
//! image ─ backbone (ResNet) ─ neck (SECONDFPN) ─ height_net ─┬─ context ──┐
//!                                                           └─ height ───┴─ dmsc ─ lift ─ voxel_pool ─ vpf
//!       ─ bev (trunk + neck) ─ head (CenterPoint) ─ boxes
//! ```
//! One frame is one recorder: one encoder, one submit; the camera-dependent
//! state (gates, frustum geometry, pooling plan) is computed once per camera.

pub mod backbone;
pub mod bev;
pub mod camera;
pub mod config;
pub mod diff;
pub mod dmsc;
pub mod head;
pub mod height_net;
pub mod layers;
pub mod lift;
pub mod neck;
pub mod preprocess;
pub mod stages;
pub mod voxel_pool;
pub mod vpf;
pub mod weights;

use std::path::{Path, PathBuf};
use std::sync::Arc;

use crate::gpu::{Captured, Gpu, GpuError, Recorder, Tensor};
pub use crate::post::Detection;
use crate::post::{decode_task, Box3d, Dims, Map, TaskOutputs};
pub use camera::CameraInputs;
pub use config::ModelConfig;
pub use voxel_pool::PoolMode;
pub use weights::Weights;

#[derive(Debug, thiserror::Error)]
pub enum ModelError {
    #[error("{}: {detail}", path.display())]
    Io { path: PathBuf, detail: String },
    #[error("{}: {detail}", path.display())]
    Manifest { path: PathBuf, detail: String },
    #[error("layer `{layer}`: {detail}")]
    Layer { layer: String, detail: String },
    #[error("{what}: {detail}")]
    Input { what: String, detail: String },
    #[error(transparent)]
    Gpu(#[from] GpuError),
}

/// What depends only on the camera: computed once, reused every frame.
pub struct CameraState {
    pub inputs: CameraInputs,
    gates: height_net::Gates,
    geometry: Tensor,
    plan: voxel_pool::PoolPlan,
}

/// The whole network on one device.
pub struct Network {
    pub gpu: Arc<Gpu>,
    pub config: ModelConfig,
    pub name: String,
    img_backbone: backbone::ResNet,
    img_neck: neck::SecondFpn,
    height_net: height_net::HeightNet,
    dmsc: Option<dmsc::Dmsc>,
    vpf: Option<vpf::Vpf>,
    bev: bev::BevEncoder,
    head: head::CenterHead,
    pub pool_mode: PoolMode,
}

/// A frame's results: the raw head outputs read back, and what capture mode
/// copied.
pub struct FrameOutput {
    pub detections: Vec<Detection>,
    pub captured: Captured,
}

impl Network {
    pub fn load(gpu: Arc<Gpu>, dir: &Path) -> Result<Network, ModelError> {
        let wt = Weights::load(dir)?;
        Self::build(gpu, &wt)
    }

    pub fn build(gpu: Arc<Gpu>, wt: &Weights) -> Result<Network, ModelError> {
        let g = &*gpu;
        let cfg = wt.config.clone();
        Ok(Network {
            img_backbone: backbone::ResNet::load(g, wt, "backbone.img_backbone", true)?,
            img_neck: neck::SecondFpn::load(g, wt, "backbone.img_neck")?,
            height_net: height_net::HeightNet::load(g, wt)?,
            dmsc: if cfg.dmsc.enabled { Some(dmsc::Dmsc::load(g, wt)?) } else { None },
            vpf: if cfg.vpf.enabled { Some(vpf::Vpf::load(g, wt)?) } else { None },
            bev: bev::BevEncoder::load(g, wt)?,
            head: head::CenterHead::load(g, wt)?,
            name: wt.name.clone(),
            pool_mode: PoolMode::Segments,
            config: cfg,
            gpu,
        })
    }

    /// Gates, frustum geometry and pooling plan for a camera.
    pub fn camera_state(&self, inputs: &CameraInputs) -> Result<CameraState, ModelError> {
        let geom = lift::geometry(&self.config, inputs);
        let cells = lift::cells(&self.config, &geom);
        let (fh, fw) = self.config.feature_hw();
        let d = self.config.height_bins.num;
        Ok(CameraState {
            gates: self.height_net.gates(&self.gpu, &inputs.camera_vector())?,
            geometry: self.gpu.upload(&[d, fh, fw, 3], &geom.iter().map(|&v| v as f32).collect::<Vec<f32>>())?,
            plan: voxel_pool::PoolPlan::new(&self.gpu, &cells, fh * fw)?,
            inputs: inputs.clone(),
        })
    }

    /// Records the whole network for a preprocessed input [1, 3, H, W];
    /// returns the head outputs per task (stages are copied out in capture mode).
    pub fn record(&self, rec: &mut Recorder<'_>, input: &Tensor, cam: &CameraState) -> Result<Vec<TaskOutputs<Tensor>>, ModelError> {
        rec.stage(stages::INPUT, input);
        let c = self.img_backbone.forward(rec, input)?;
        for (i, t) in c.iter().enumerate() {
            rec.stage(&stages::backbone(i), t);
        }
        rec.mark("backbone");
        let x = self.img_neck.forward(rec, &c)?;
        rec.stage(stages::NECK, &x);
        rec.mark("neck");
        let h = self.height_net.forward(rec, &x, &cam.gates)?;
        rec.stage(stages::CONTEXT, &h.context);
        rec.stage(stages::HEIGHT_FEAT, &h.height_feat);
        rec.stage(stages::HEIGHT_PROB, &h.height_prob);
        rec.mark("height_net");
        let context = match &self.dmsc {
            Some(d) => {
                let y = d.forward(rec, &h.context, &h.height_feat)?;
                rec.stage(stages::DMSC, &y);
                rec.mark("dmsc");
                y
            }
            None => h.context,
        };
        rec.stage(stages::GEOMETRY, &cam.geometry);
        let [nx, ny, _] = self.config.cells();
        let mut bev = voxel_pool::voxel_pool(rec, &cam.plan, self.pool_mode, &context, &h.height_prob, (ny, nx))?;
        rec.stage(stages::VOXEL_POOL, &bev);
        rec.mark("voxel_pool");
        if let Some(v) = &self.vpf {
            bev = v.forward(rec, &bev)?;
            rec.stage(stages::VPF, &bev);
            rec.mark("vpf");
        }
        let feat = self.bev.forward(rec, &bev)?;
        rec.mark("bev");
        let outs = self.head.forward(rec, &feat)?;
        rec.mark("head");
        Ok(outs)
    }

    /// One frame: upload the input, record, submit once, read back the head
    /// outputs, decode and suppress.
    pub fn run(&self, input: &[f32], cam: &CameraState, capture: bool) -> Result<FrameOutput, ModelError> {
        let (h, w) = (self.config.image.height, self.config.image.width);
        if input.len() != 3 * h * w {
            return Err(ModelError::Input {
                what: "network input".into(), detail: format!("{} values, expected 3×{h}×{w}", input.len())
            });
        }
        let x = self.gpu.upload(&[1, 3, h, w], input)?;
        let mut rec = self.gpu.recorder().with_capture(capture);
        let outs = self.record(&mut rec, &x, cam)?;
        if !capture {
            for (t, task) in outs.iter().enumerate() {
                for (name, tensor) in task.iter() {
                    rec.read_back(&stages::head(t, name), tensor);
                }
            }
        }
        let captured = rec.submit()?;
        FrameOutput::decode(&self.config, captured, capture)
    }
}

impl FrameOutput {
    /// Decodes the head outputs in `captured`; with `capture`, the boxes are
    /// added to it as the `boxes` stage.
    pub(crate) fn decode(config: &ModelConfig, mut captured: Captured, capture: bool) -> Result<FrameOutput, ModelError> {
        let detections = decode_heads(config, |n| captured.get(n))?;
        if capture {
            let rows: Vec<f32> = detections.iter().flat_map(|d| d.row()).collect();
            captured.tensors.push((stages::BOXES.into(), vec![detections.len(), Detection::ROW], rows));
        }
        Ok(FrameOutput { detections, captured })
    }
}

/// Boxes from every task's head outputs, looked up by stage name
/// (`head.<task>.<output>`, [1, C, H, W]; an output the head lacks is absent):
/// the engine's read-back and the onnxruntime backend's outputs go through
/// the same decoding and NMS.
pub fn decode_heads<'a>(
    config: &ModelConfig,
    get: impl Fn(&str) -> Option<(&'a [usize], &'a [f32])>,
) -> Result<Vec<Detection>, ModelError> {
    let mut dets = Vec::new();
    let mut offset = 0;
    for (t, classes) in config.head.tasks.iter().enumerate() {
        let map = |name: &str| -> Result<Option<Map<'a>>, ModelError> {
            let stage = stages::head(t, name);
            match get(&stage) {
                Some((&[1, channels, h, w], data)) if data.len() == channels * h * w => Ok(Some(Map { data, channels, hw: (h, w) })),
                Some((shape, _)) => Err(ModelError::Input { what: stage, detail: format!("shape {shape:?}, expected [1, C, H, W]") }),
                None => Ok(None),
            }
        };
        let maps = TaskOutputs {
            reg: map("reg")?,
            height: map("height")?,
            dim: map("dim")?,
            rot: map("rot")?,
            vel: map("vel")?,
            heatmap: map("heatmap")?
                .ok_or_else(|| ModelError::Input { what: stages::head(t, "heatmap"), detail: "no such head output".into() })?,
        };
        dets.extend(decode_task(&config.coder, &config.nms, t, offset, &maps));
        offset += classes.len();
    }
    Ok(dets)
}

/// Which network computes a frame.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub enum Backend {
    /// The WGSL engine on the GPU (or lavapipe).
    #[default]
    Engine,
    /// onnxruntime on the CPU, on the export's `model.onnx` (cargo feature
    /// `onnxruntime`).
    OnnxRuntime,
}

impl Backend {
    pub fn name(self) -> &'static str {
        match self {
            Backend::Engine => "engine",
            Backend::OnnxRuntime => "onnxruntime",
        }
    }
}

enum Runner {
    // Boxed: the engine's network is large beside the other variant.
    Engine {
        net: Box<Network>,
        camera: Option<CameraState>,
    },
    #[cfg(feature = "onnxruntime")]
    Onnx(crate::onnx::OnnxNetwork),
}

/// A model loaded once, detecting frame after frame; the state of the last
/// camera is kept and reused while the calibration stays the same.
pub struct Detector {
    runner: Runner,
    config: ModelConfig,
    name: String,
    classes: Vec<String>,
}

impl Detector {
    pub fn load(gpu: &Arc<Gpu>, weights_dir: &Path) -> Result<Detector, ModelError> {
        Self::build(gpu, &Weights::load(weights_dir)?)
    }

    /// From weights already read and checked ([`Weights::load`] needs no GPU,
    /// so a bad model is refused before one starts).
    pub fn build(gpu: &Arc<Gpu>, weights: &Weights) -> Result<Detector, ModelError> {
        let net = Network::build(gpu.clone(), weights)?;
        Ok(Detector {
            classes: net.config.class_names(),
            config: net.config.clone(),
            name: net.name.clone(),
            runner: Runner::Engine { net: Box::new(net), camera: None },
        })
    }

    /// The onnxruntime backend on `weights_dir/model.onnx` (`threads`:
    /// intra-op threads, all cores when `None`).
    #[cfg(feature = "onnxruntime")]
    pub fn onnxruntime(weights_dir: &Path, threads: Option<usize>) -> Result<Detector, ModelError> {
        let net = crate::onnx::OnnxNetwork::load(weights_dir, threads)?;
        Ok(Detector { classes: net.config.class_names(), config: net.config.clone(), name: net.name.clone(), runner: Runner::Onnx(net) })
    }

    /// Network input (width, height).
    pub fn input_size(&self) -> (u32, u32) {
        (self.config.image.width as u32, self.config.image.height as u32)
    }

    pub fn class_names(&self) -> &[String] {
        &self.classes
    }

    pub fn config(&self) -> &ModelConfig {
        &self.config
    }

    pub fn name(&self) -> &str {
        &self.name
    }

    pub fn backend(&self) -> Backend {
        match &self.runner {
            Runner::Engine { .. } => Backend::Engine,
            #[cfg(feature = "onnxruntime")]
            Runner::Onnx(_) => Backend::OnnxRuntime,
        }
    }

    /// The engine's network (`None` for the onnxruntime backend).
    pub fn network(&self) -> Option<&Network> {
        match &self.runner {
            Runner::Engine { net, .. } => Some(net),
            #[cfg(feature = "onnxruntime")]
            Runner::Onnx(_) => None,
        }
    }

    /// One line for logs and run summaries: model and what runs it.
    pub fn describe(&self) -> String {
        match &self.runner {
            Runner::Engine { net, .. } => format!("{} on {}", self.name, net.gpu.info().name),
            #[cfg(feature = "onnxruntime")]
            Runner::Onnx(_) => format!("{} on {}", self.name, crate::onnx::OnnxNetwork::describe_library()),
        }
    }

    /// The frame's calibration in the model's reference plane.
    pub fn model_calib(&self, calib: &crate::camera::Calib) -> Result<crate::camera::Calib, ModelError> {
        calib.in_reference(&self.config.height_reference).map_err(|e| ModelError::Input { what: "calibration".into(), detail: e.0 })
    }

    /// Runs one frame (a calibration of any layout) and returns the network's
    /// outputs; the boxes after NMS are in the model's ego frame (z = 0 on its
    /// reference plane, see [`Detector::model_calib`]).
    pub fn detect_raw(&mut self, image: &image::RgbImage, calib: &crate::camera::Calib, capture: bool) -> Result<FrameOutput, ModelError> {
        let model_calib = self.model_calib(calib)?;
        self.run_in_model_frame(image, &model_calib, capture)
    }

    fn run_in_model_frame(
        &mut self,
        image: &image::RgbImage,
        model_calib: &crate::camera::Calib,
        capture: bool,
    ) -> Result<FrameOutput, ModelError> {
        let (w, h) = (image.width() as usize, image.height() as usize);
        let input = preprocess::preprocess(image.as_raw(), w, h, &self.config);
        let inputs = CameraInputs::from_calib(model_calib, (h, w), &self.config)?;
        match &mut self.runner {
            Runner::Engine { net, camera } => {
                if camera.as_ref().map(|c| c.inputs != inputs).unwrap_or(true) {
                    // The old state's buffers go back to the pool first, so the
                    // new camera's (same sizes) reuse them.
                    *camera = None;
                    *camera = Some(net.camera_state(&inputs)?);
                }
                net.run(&input, camera.as_ref().expect("set above"), capture)
            }
            #[cfg(feature = "onnxruntime")]
            Runner::Onnx(net) => net.run(&input, &inputs, capture),
        }
    }

    /// Runs one frame: boxes in the frame's own ego frame
    /// ([`Calib::camera_to_ego`](crate::camera::Calib::camera_to_ego) of
    /// `calib`), centre at the box centre.
    pub fn detect(&mut self, image: &image::RgbImage, calib: &crate::camera::Calib) -> Result<Vec<Box3d>, ModelError> {
        let model_calib = self.model_calib(calib)?;
        let out = self.run_in_model_frame(image, &model_calib, false)?;
        let boxes = out.detections.iter().map(|d| self.to_box(d));
        if model_calib == *calib {
            return Ok(boxes.collect());
        }
        let model_to_frame = calib.camera_to_ego() * model_calib.ego_to_cam();
        Ok(boxes.map(|b| b.transformed(&model_to_frame)).collect())
    }

    pub fn to_box(&self, d: &Detection) -> Box3d {
        Box3d {
            center: glam::DVec3::new(d.x as f64, d.y as f64, d.z as f64 + d.h as f64 / 2.0),
            size: Dims { l: d.l as f64, w: d.w as f64, h: d.h as f64 },
            yaw: d.yaw as f64,
            score: d.score,
            label: self.classes.get(d.label).cloned().unwrap_or_else(|| format!("class{}", d.label)),
        }
    }
}
