//! Detections after the network: the box type and CPU non-maximum suppression.

mod boxes;
mod nms;

pub use boxes::{Box3d, Dims};
pub use nms::circle_nms;
