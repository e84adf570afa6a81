//! Boxes as label files see them: which convention a frame's files follow,
//! ego-frame boxes as camera-frame KITTI labels, and a frame's ground truth
//! read into the camera frame that evaluation and drawing use.

use std::path::Path;

use super::bevheight::{self, Protocol};
use super::{read_dair_labels, read_kitti_labels, DairObject, KittiObject, LabelError};
use crate::camera::Calib;
use crate::post::Box3d;

/// Which convention a frame's files follow.
#[derive(Debug, Clone, Copy, PartialEq, Eq, serde::Serialize)]
pub enum FrameKind {
    Dair,
    Rope3d,
    Kitti,
}

impl FrameKind {
    pub fn name(self) -> &'static str {
        match self {
            FrameKind::Dair => "DAIR-V2X-I",
            FrameKind::Rope3d => "Rope3D",
            FrameKind::Kitti => "KITTI",
        }
    }
}

/// How a label file's `ry` relates to the box heading.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Heading {
    /// KITTI / DAIR-V2X's converter: the camera-frame heading flattened onto
    /// the camera's x-z plane.
    CameraPlane,
    /// Rope3D: `ry` whose heading, taken into the ground frame, has the
    /// box's ground yaw (see [`crate::camera::GroundFrame::camera_ry`]);
    /// exact for boxes standing on a tilted ground.
    Ground,
}

impl FrameKind {
    pub fn heading(self) -> Heading {
        match self {
            FrameKind::Rope3d => Heading::Ground,
            FrameKind::Dair | FrameKind::Kitti => Heading::CameraPlane,
        }
    }
}

/// A box of the ego frame as a camera-frame label (bottom centre, h w l, ry)
/// with its projected, clipped image box and its score.
pub fn camera_label(b: &Box3d, calib: &Calib, heading: Heading, image_size: (u32, u32)) -> KittiObject {
    let e2c = calib.ego_to_cam();
    let mut o = KittiObject::from_box(b, &e2c, calib, image_size);
    if heading == Heading::Ground {
        let frame = calib.ground().frame();
        let h_cam = e2c.transform_vector3(b.heading().extend(0.0));
        let g = frame.cam_to_ground() * h_cam;
        o.ry = frame.camera_ry(g.y.atan2(g.x));
        o.alpha = crate::camera::wrap_angle(o.ry - o.location.x.atan2(o.location.z));
    }
    o
}

/// Ground truth of a frame as camera-frame labels (evaluation's frame).
/// DAIR-V2X-I labels (virtual-LiDAR boxes) are converted with the exact
/// camera-frame heading and keep their own 2D box, truncation and occlusion
/// states; `--protocol bevheight` converts both layouts as BEVHeight's
/// converters do ([`crate::io::bevheight`]).
pub fn read_ground_truth(
    kind: FrameKind,
    label: &Path,
    calib: &Calib,
    image_size: (u32, u32),
    protocol: Protocol,
) -> Result<Vec<KittiObject>, LabelError> {
    Ok(match (kind, protocol) {
        (FrameKind::Rope3d | FrameKind::Kitti, Protocol::Heightformer) => read_kitti_labels(label)?,
        (FrameKind::Dair, Protocol::Heightformer) => {
            read_dair_labels(label)?.iter().map(|d| dair_to_camera(d, calib, image_size)).collect()
        }
        (FrameKind::Rope3d, Protocol::Bevheight) => read_kitti_labels(label)?.iter().filter_map(bevheight::rope3d_ground_truth).collect(),
        (FrameKind::Dair, Protocol::Bevheight) => {
            let l2c = calib.lidar_to_cam().ok_or_else(|| LabelError::invalid(label, "its calibration has no virtual-LiDAR transform"))?;
            read_dair_labels(label)?.iter().filter_map(|d| bevheight::dair_ground_truth(d, &l2c)).collect()
        }
        (FrameKind::Kitti, Protocol::Bevheight) => {
            return Err(LabelError::invalid(label, "--protocol bevheight converts DAIR-V2X-I and Rope3D ground truth, not KITTI"));
        }
    })
}

fn dair_to_camera(d: &DairObject, calib: &Calib, image_size: (u32, u32)) -> KittiObject {
    let mut o = camera_label(&d.to_box(), calib, Heading::CameraPlane, image_size);
    o.truncated = d.truncated_state as f64;
    o.occluded = d.occluded_state;
    o.bbox = d.bbox;
    o.score = d.score;
    o
}

/// Ground truth prepared for drawing on a frame loaded at `scale`: every
/// box as a camera-frame label in the ground heading convention, which
/// places it exactly when drawn standing on the calibration's ground; 2D
/// boxes scaled to the image.
pub fn ground_truth_for_drawing(
    kind: FrameKind,
    label: &Path,
    calib: &Calib,
    image_size: (u32, u32),
    scale: f64,
) -> Result<Vec<KittiObject>, LabelError> {
    let mut objects = match kind {
        FrameKind::Rope3d | FrameKind::Kitti => read_kitti_labels(label)?,
        FrameKind::Dair => read_dair_labels(label)?
            .iter()
            .map(|d| {
                let mut o = camera_label(&d.to_box(), calib, Heading::Ground, image_size);
                o.bbox = d.bbox;
                o.score = None;
                o
            })
            .collect(),
    };
    for o in &mut objects {
        o.bbox = o.bbox.map(|v| v * scale);
    }
    Ok(objects)
}
