//! Detections after the network: CenterPoint decoding of the head outputs,
//! CPU non-maximum suppression and the box type.

mod boxes;
mod decode;
mod nms;

pub use boxes::{Box3d, Dims};
pub use decode::{decode_task, Coder, Detection, Map, Nms, TaskOutputs};
pub use nms::circle_nms;
