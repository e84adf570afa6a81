//! heightformer: roadside monocular 3D object detection (HeightFormer / BEVHeight)
//! as WGSL compute shaders on wgpu.
//!
//! Layers:
//! - [`gpu`]: adapter choice, tensors, buffer pool, pipeline cache, the recorder
//!   (one encoder and one submit per pass, with an optional capture of named stages).
//! - [`ops`]: one kernel family per module, each paired with `shaders/<name>.wgsl`
//!   and a CPU reference used by the tests.
//! - [`camera`]: calibration formats, the ground plane and the virtual frame.
//! - [`post`]: box types and CPU non-maximum suppression.
//! - [`io`]: label formats, dataset layouts, atomic writers, drawing.
//! - [`eval`]: AP|R40 (3D and BEV) and the Rope3D score.
//! - [`cli`]: the command line's pipelines (`detect`, `eval`, `draw`), input
//!   resolution, outputs, logging and progress.

pub mod camera;
pub mod cli;
pub mod eval;
pub mod gpu;
pub mod io;
pub mod model;
#[cfg(feature = "onnxruntime")]
pub mod onnx;
pub mod ops;
pub mod post;

pub use gpu::{Gpu, GpuError, Recorder, Tensor};
