//! Files in and out: label formats (KITTI / Rope3D `label_2`, DAIR-V2X-I
//! JSON) and boxes converted to them, dataset layouts, atomic writers, and
//! drawing.

mod atomic;
pub mod bevheight;
mod dair;
mod dataset;
mod draw;
mod error;
mod font;
mod kitti;
mod labels;

pub use atomic::write_atomic;
pub use dair::{read_dair_labels, write_dair_labels, DairObject};
pub use dataset::{Dataset, DatasetKind, FrameFiles, IMAGE_EXTENSIONS};
pub use draw::{class_color, draw_boxes, load_rgb, project_box, render_bev, BevView, BoxPlacement, Canvas};
pub use error::LabelError;
pub use kitti::{image_box, read_kitti_detections, read_kitti_labels, write_kitti_labels, KittiObject};
pub use labels::{camera_label, ground_truth_for_drawing, read_ground_truth, FrameKind, Heading};
