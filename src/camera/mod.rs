//! Cameras: calibration files (DAIR-V2X-I, Rope3D, KITTI), the ground plane,
//! the virtual ground-aligned frame BEVHeight lifts into, ray geometry, and
//! the rule that fits a calibration to an image.
//!
//! All geometry here is `f64`: these are per-frame CPU computations whose
//! results are compared against pixel-level references, and the extra
//! precision costs nothing.

mod calib;
mod error;
mod fit;
mod formats;
mod ground;
mod reference;

pub use calib::Calib;
pub(crate) use error::json_error_message;
pub use error::CalibError;
pub use fit::{calibrated_size, fit_calibration, MIN_IMAGE_SIDE, NATIVE_SIZE};
pub use formats::{read_dair_calib, read_denorm, read_kitti_calib, read_rope3d_calib, KittiCalibFile};
pub use ground::{wrap_angle, GroundFrame, GroundPlane};
pub use reference::{HeightReference, PlaneKind, ReferenceError, ReferencePlane};
