//! Which image a calibration belongs to: the rule that accepts an image for a
//! calibration file, as it is or as a uniformly resized copy of the frame the
//! file was made for, and the calibration rescaled to match.

use std::path::Path;

use glam::DMat3;

use super::{Calib, CalibError};

/// The size of every DAIR-V2X-I and Rope3D image (width, height).
pub const NATIVE_SIZE: (u32, u32) = (1920, 1080);

fn principal_point_near_centre(k: DMat3, (w, h): (u32, u32)) -> bool {
    let (cx, cy) = (k.z_axis.x, k.z_axis.y);
    let (w, h) = (w as f64, h as f64);
    (cx - w / 2.0).abs() <= w / 4.0 && (cy - h / 2.0).abs() <= h / 4.0
}

/// Smallest image side the detector takes, pixels.
pub const MIN_IMAGE_SIDE: u32 = 32;

/// Whether `(w, h)` has the shape of `(fw, fh)` up to a pixel of rounding.
fn same_shape((w, h): (u32, u32), (fw, fh): (u32, u32)) -> bool {
    (w as u64 * fh as u64).abs_diff(h as u64 * fw as u64) <= fw.max(fh) as u64
}

/// The rule that decides whether an image belongs to a calibration.
///
/// Where the calibration file gives the image size it was made for
/// (DAIR-V2X-I's `width` / `height`), the image must have that size or be a
/// uniformly scaled copy of such a frame. Otherwise real cameras have their
/// principal point close to the image centre, so an image is accepted as is
/// when the principal point lies within the middle half of it in both
/// directions; failing that, when the image has the 16:9 shape of the
/// datasets' 1920×1080 frames and the principal point fits such a frame, it
/// is taken to be a uniformly resized copy. A copy gets the first two rows of
/// P scaled by its width over the frame's. Anything else is refused, naming
/// both files; so are images under 32 pixels a side.
pub fn fit_calibration(calib: &Calib, (w, h): (u32, u32), image: &Path, calib_file: &Path) -> Result<(Calib, f64), CalibError> {
    if w < MIN_IMAGE_SIDE || h < MIN_IMAGE_SIDE {
        return Err(CalibError::image(
            image,
            format!("image is {w}×{h} pixels; the detector needs at least {MIN_IMAGE_SIDE}×{MIN_IMAGE_SIDE}"),
        ));
    }
    let k = calib.k();
    let scaled = |(nw, _nh): (u32, u32)| -> Result<(Calib, f64), CalibError> {
        let s = w as f64 / nw as f64;
        let mut p = calib.projection();
        for row in p.iter_mut().take(2) {
            for v in row.iter_mut() {
                *v *= s;
            }
        }
        let c = Calib::new(p, *calib.ground(), calib.lidar_to_cam(), calib_file)?.with_plane(calib.plane()).with_frame_size(Some((w, h)));
        Ok((c, s))
    };
    if let Some(frame) = calib.frame_size() {
        if (w, h) == frame {
            return Ok((calib.clone(), 1.0));
        }
        if same_shape((w, h), frame) {
            return scaled(frame);
        }
        return Err(CalibError::image(
            image,
            format!(
                "image is {w}×{h}, but its calibration {} is for a {}×{} frame (nor is the image a uniformly scaled copy of one)",
                calib_file.display(),
                frame.0,
                frame.1
            ),
        ));
    }
    if principal_point_near_centre(k, (w, h)) {
        return Ok((calib.clone(), 1.0));
    }
    let (nw, nh) = NATIVE_SIZE;
    if same_shape((w, h), NATIVE_SIZE) && (w, h) != NATIVE_SIZE && principal_point_near_centre(k, NATIVE_SIZE) {
        return scaled(NATIVE_SIZE);
    }
    Err(CalibError::image(
        image,
        format!(
            "image is {w}×{h}, but the principal point ({:.1}, {:.1}) of its calibration {} is not near its centre; the image \
             does not belong to this calibration (accepted: a principal point within the middle half of the image, or a uniformly \
             scaled copy of a {nw}×{nh} frame)",
            k.z_axis.x,
            k.z_axis.y,
            calib_file.display()
        ),
    ))
}

/// The image size a calibration describes, for frames whose pixels are not
/// read (evaluation): the file's own where it gives one, else the native
/// size when the image is a scaled copy.
pub fn calibrated_size(calib: &Calib, image: &Path) -> (u32, u32) {
    if let Some(size) = calib.frame_size() {
        return size;
    }
    match image::image_dimensions(image) {
        Ok(size) if principal_point_near_centre(calib.k(), size) => size,
        _ => NATIVE_SIZE,
    }
}
