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
            geometry: self.gpu.upload(&[d, fh, fw, 3], &geom)?,
            plan: voxel_pool::PoolPlan::new(&self.gpu, &cells)?,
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
        let mut captured = rec.submit()?;
        let detections = self.decode(&captured, &outs)?;
        if capture {
            let rows: Vec<f32> = detections.iter().flat_map(|d| d.row()).collect();
            captured.tensors.push((stages::BOXES.into(), vec![detections.len(), Detection::ROW], rows));
        }
        Ok(FrameOutput { detections, captured })
    }

    fn decode(&self, cap: &Captured, outs: &[TaskOutputs<Tensor>]) -> Result<Vec<Detection>, ModelError> {
        let mut dets = Vec::new();
        let mut offset = 0;
        for (t, (task, classes)) in outs.iter().zip(&self.config.head.tasks).enumerate() {
            let maps = task.try_map(|name, tensor| {
                let stage = stages::head(t, name);
                let (_, data) = cap.get(&stage).ok_or(ModelError::Input { what: stage, detail: "was not read back".into() })?;
                let s = tensor.shape();
                Ok::<_, ModelError>(Map { data, channels: s[1], hw: (s[2], s[3]) })
            })?;
            dets.extend(decode_task(&self.config.coder, &self.config.nms, t, offset, &maps));
            offset += classes.len();
        }
        Ok(dets)
    }
}

/// A model loaded once, detecting frame after frame; the state of the last
/// camera is kept and reused while the calibration stays the same.
pub struct Detector {
    net: Network,
    camera: Option<CameraState>,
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
        Ok(Detector { classes: net.config.class_names(), net, camera: None })
    }

    /// Network input (width, height).
    pub fn input_size(&self) -> (u32, u32) {
        (self.net.config.image.width as u32, self.net.config.image.height as u32)
    }

    pub fn class_names(&self) -> &[String] {
        &self.classes
    }

    pub fn network(&self) -> &Network {
        &self.net
    }

    /// The frame's calibration in the model's reference plane.
    pub fn model_calib(&self, calib: &crate::camera::Calib) -> Result<crate::camera::Calib, ModelError> {
        calib.in_reference(&self.net.config.height_reference).map_err(|e| ModelError::Input { what: "calibration".into(), detail: e.0 })
    }

    /// The camera state for a calibration already in the model's plane.
    fn camera(&mut self, model_calib: &crate::camera::Calib, source: (usize, usize)) -> Result<&CameraState, ModelError> {
        let inputs = CameraInputs::from_calib(model_calib, source, &self.net.config)?;
        if self.camera.as_ref().map(|c| c.inputs != inputs).unwrap_or(true) {
            // The old state's buffers go back to the pool first, so the new
            // camera's (same sizes) reuse them.
            self.camera = None;
            self.camera = Some(self.net.camera_state(&inputs)?);
        }
        Ok(self.camera.as_ref().expect("set above"))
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
        let input = preprocess::preprocess(image.as_raw(), w, h, &self.net.config);
        self.camera(model_calib, (h, w))?;
        let cam = self.camera.as_ref().expect("set above");
        self.net.run(&input, cam, capture)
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
