//! heightformer: roadside monocular 3D object detection (HeightFormer / BEVHeight)
//! as WGSL compute shaders on wgpu.
//!
//! Layers:
//! - [`gpu`]: adapter choice, tensors, buffer pool, pipeline cache, the recorder
//!   (one encoder and one submit per pass, with an optional capture of named stages).
//! - [`ops`]: one kernel family per module, each paired with `shaders/<name>.wgsl`
//!   and a CPU reference used by the tests.

pub mod gpu;
pub mod ops;

pub use gpu::{Gpu, GpuError, Recorder, Tensor};
