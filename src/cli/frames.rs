//! From what the user typed to frames: dataset roots, single images with
//! their calibration files, frame-id lists, and loading a planned frame
//! (its image fitted to its calibration by [`crate::camera::fit_calibration`]).

use std::path::{Path, PathBuf};

use anyhow::{anyhow, bail, Context, Result};
use glam::DVec3;
use image::RgbImage;

use crate::camera::{fit_calibration, read_dair_calib, read_kitti_calib, read_rope3d_calib, Calib, GroundPlane, PlaneKind, NATIVE_SIZE};
use crate::io::{load_rgb, Dataset, DatasetKind, FrameKind};

/// KITTI calibration files carry no ground plane; without `--camera-height`
/// the camera is taken to be level, 1.65 m above the road (KITTI's rig).
pub const KITTI_CAMERA_HEIGHT: f64 = 1.65;

/// Where a frame's calibration comes from.
#[derive(Debug, Clone, PartialEq)]
pub enum CalibSource {
    Dair {
        intrinsic: PathBuf,
        extrinsic: PathBuf,
        /// The virtual-LiDAR plane's height above the road, where the user gave it.
        plane_above_road: Option<f64>,
    },
    Rope3d {
        calib: PathBuf,
        denorm: PathBuf,
    },
    Kitti {
        calib: PathBuf,
        camera_height: f64,
    },
}

impl CalibSource {
    pub fn kind(&self) -> FrameKind {
        match self {
            CalibSource::Dair { .. } => FrameKind::Dair,
            CalibSource::Rope3d { .. } => FrameKind::Rope3d,
            CalibSource::Kitti { .. } => FrameKind::Kitti,
        }
    }

    /// The file whose name stands for the calibration in messages.
    pub fn primary(&self) -> &Path {
        match self {
            CalibSource::Dair { intrinsic, .. } => intrinsic,
            CalibSource::Rope3d { calib, .. } | CalibSource::Kitti { calib, .. } => calib,
        }
    }

    pub fn read(&self) -> Result<Calib> {
        Ok(match self {
            CalibSource::Dair { intrinsic, extrinsic, plane_above_road } => {
                read_dair_calib(intrinsic, extrinsic)?.with_plane(PlaneKind::VirtualLidar { above_road: *plane_above_road })
            }
            CalibSource::Rope3d { calib, denorm } => read_rope3d_calib(calib, denorm)?,
            CalibSource::Kitti { calib, camera_height } => {
                let ground = GroundPlane::from_point_normal(DVec3::new(0.0, *camera_height, 0.0), DVec3::new(0.0, -1.0, 0.0))
                    .map_err(|e| anyhow!("--camera-height {camera_height}: {e}"))?;
                read_kitti_calib(calib, ground)?
            }
        })
    }
}

/// One frame to process.
#[derive(Debug, Clone, PartialEq)]
pub struct FrameInput {
    pub id: String,
    pub image: PathBuf,
    pub calib: CalibSource,
    /// Ground truth, where there is a label file.
    pub label: Option<PathBuf>,
}

impl FrameInput {
    pub fn kind(&self) -> FrameKind {
        self.calib.kind()
    }

    /// The ground-truth label file, or an error naming the frame.
    pub fn label_file(&self) -> Result<&Path> {
        self.label.as_deref().ok_or_else(|| anyhow!("frame `{}` has no label file", self.id))
    }
}

/// A frame as planned: either ready to load, or already known to be bad
/// (an id the dataset does not have), with the reason.
#[derive(Debug, Clone)]
pub struct Planned {
    pub id: String,
    /// Output sub-folder: empty for a single input, the input's name when a
    /// run has several (`samples/dair` and `samples/rope3d` → `dair/`, `rope3d/`).
    pub group: String,
    pub input: std::result::Result<FrameInput, String>,
}

impl Planned {
    /// `group/id`, or just the id.
    pub fn label(&self) -> String {
        if self.group.is_empty() {
            self.id.clone()
        } else {
            format!("{}/{}", self.group, self.id)
        }
    }
}

/// What the user gave on the command line.
#[derive(Debug, Clone, Default)]
pub struct InputSpec {
    /// Dataset roots and image files.
    pub paths: Vec<PathBuf>,
    /// For an image: DAIR intrinsic JSON, or a Rope3D / KITTI calib text.
    pub calib: Option<PathBuf>,
    /// For a DAIR intrinsic: the virtuallidar_to_camera JSON.
    pub extrinsic: Option<PathBuf>,
    /// For a Rope3D calib: the denorm file.
    pub denorm: Option<PathBuf>,
    /// For a KITTI calib: the camera's height above the road.
    pub camera_height: Option<f64>,
    /// For DAIR-V2X-I frames: the virtual-LiDAR plane's height above the
    /// road (needed only by models that measure heights from the road).
    pub virtual_lidar_height: Option<f64>,
    /// Restricts dataset roots to these frames.
    pub ids: Option<Vec<String>>,
    /// Frames without a label file are left out (evaluation, drawing ground truth).
    pub need_labels: bool,
}

/// Parses `--ids`: a file with one id per line (blank lines and `#`
/// comments ignored; commas and spaces also separate), or a comma-separated list.
pub fn parse_ids(arg: &str) -> Result<Vec<String>> {
    let path = Path::new(arg);
    let text = if path.is_file() {
        std::fs::read_to_string(path).with_context(|| format!("{}: cannot read", path.display()))?
    } else {
        arg.to_string()
    };
    let ids: Vec<String> = text
        .lines()
        .map(|l| l.split('#').next().unwrap_or(""))
        .flat_map(|l| l.split([',', ' ', '\t']))
        .map(str::trim)
        .filter(|s| !s.is_empty())
        .map(String::from)
        .collect();
    // Ids name output files: one that is not a plain file name could reach
    // outside the output folder.
    if let Some(bad) = ids.iter().find(|id| id.contains(['/', '\\', '\0']) || *id == "." || *id == "..") {
        let origin = if path.is_file() { format!("{}", path.display()) } else { "--ids".to_string() };
        bail!("{origin}: frame id `{bad}` is not a plain file name (no `/`, `\\`, `.` or `..`)");
    }
    if ids.is_empty() {
        if path.is_file() {
            bail!("{}: frame-id list is empty", path.display());
        }
        bail!("--ids `{arg}`: no frame ids (give a file with one id per line, or a,b,c)");
    }
    Ok(ids)
}

fn group_names(paths: &[PathBuf]) -> Vec<String> {
    if paths.len() < 2 {
        return vec![String::new(); paths.len()];
    }
    let mut names: Vec<String> = Vec::new();
    for p in paths {
        let base = if p.is_dir() { p.file_name() } else { p.file_stem() }
            .map(|s| s.to_string_lossy().to_string())
            .filter(|s| !s.is_empty())
            .unwrap_or_else(|| "input".into());
        let mut name = base.clone();
        let mut n = 2;
        while names.contains(&name) {
            name = format!("{base}-{n}");
            n += 1;
        }
        names.push(name);
    }
    names
}

/// Turns the inputs into frames. Errors here are fatal (nothing to run):
/// a path that does not exist, a dataset root that is not one, a missing
/// calibration for an image. Ids that a dataset lacks become failed frames.
pub fn plan(spec: &InputSpec) -> Result<Vec<Planned>> {
    if spec.paths.is_empty() {
        bail!("no input given");
    }
    let singles = spec.paths.iter().filter(|p| !p.is_dir()).count();
    if singles > 1 && spec.calib.is_some() {
        bail!("--calib applies to one image; give one image, or a dataset root");
    }
    for (flag, given) in [("--calib", &spec.calib), ("--extrinsic", &spec.extrinsic), ("--denorm", &spec.denorm)] {
        if let Some(path) = given {
            // With only dataset roots given, the option would be ignored.
            if let (0, Some(root)) = (singles, spec.paths.iter().find(|p| p.is_dir())) {
                bail!(
                    "{flag} applies to an image; {} is a dataset root, whose frames carry their own \
                     calibration",
                    root.display()
                );
            }
            if !path.is_file() {
                bail!("{}: no such file ({flag})", path.display());
            }
        }
    }
    if let Some(h) = spec.camera_height {
        if !(h.is_finite() && h > 0.0 && h <= 1000.0) {
            bail!("--camera-height {h}: expected the camera's height above the road in metres, in (0, 1000]");
        }
    }
    if let Some(h) = spec.virtual_lidar_height {
        if !(h.is_finite() && h.abs() <= 100.0) {
            bail!("--virtual-lidar-height {h}: expected metres in [-100, 100]");
        }
    }
    let groups = group_names(&spec.paths);
    let mut out = Vec::new();
    for (path, group) in spec.paths.iter().zip(groups) {
        if path.is_dir() {
            out.extend(plan_root(path, spec, &group)?);
        } else if path.exists() {
            let input = plan_image(path, spec)?;
            out.push(Planned { id: input.id.clone(), group, input: Ok(input) });
        } else {
            bail!("{}: no such file or directory", path.display());
        }
    }
    Ok(out)
}

fn plan_image(image: &Path, spec: &InputSpec) -> Result<FrameInput> {
    let id =
        image.file_stem().map(|s| s.to_string_lossy().to_string()).ok_or_else(|| anyhow!("{}: not an image file name", image.display()))?;
    let Some(calib) = &spec.calib else {
        // An image inside a dataset finds its own calibration.
        if let Some(found) = frame_in_enclosing_dataset(image, &id, spec) {
            return Ok(found);
        }
        bail!(
            "{}: no calibration given; pass --calib (DAIR camera_intrinsic JSON with \
             --extrinsic, Rope3D calib with --denorm, or a KITTI calib), or give the \
             dataset root",
            image.display()
        );
    };
    let is_json = calib.extension().is_some_and(|e| e.eq_ignore_ascii_case("json"));
    let source = if is_json {
        let extrinsic = match &spec.extrinsic {
            Some(e) => e.clone(),
            None => {
                // DAIR keeps the pair side by side: calib/camera_intrinsic/{id}.json
                // and calib/virtuallidar_to_camera/{id}.json.
                let sibling = calib
                    .parent()
                    .and_then(Path::parent)
                    .zip(calib.file_name())
                    .map(|(dir, name)| dir.join("virtuallidar_to_camera").join(name));
                match sibling {
                    Some(s) if s.is_file() => s,
                    _ => bail!(
                        "{}: a DAIR-V2X-I intrinsic file needs its virtuallidar_to_camera \
                         JSON (--extrinsic FILE)",
                        calib.display()
                    ),
                }
            }
        };
        if spec.denorm.is_some() {
            bail!("--denorm goes with a Rope3D calib text, not with DAIR JSON {}", calib.display());
        }
        CalibSource::Dair { intrinsic: calib.clone(), extrinsic, plane_above_road: spec.virtual_lidar_height }
    } else if let Some(denorm) = &spec.denorm {
        CalibSource::Rope3d { calib: calib.clone(), denorm: denorm.clone() }
    } else {
        if spec.extrinsic.is_some() {
            bail!("--extrinsic goes with a DAIR-V2X-I intrinsic JSON, not with {}", calib.display());
        }
        CalibSource::Kitti { calib: calib.clone(), camera_height: spec.camera_height.unwrap_or(KITTI_CAMERA_HEIGHT) }
    };
    Ok(FrameInput { id, image: image.to_path_buf(), calib: source, label: None })
}

fn frame_in_enclosing_dataset(image: &Path, id: &str, spec: &InputSpec) -> Option<FrameInput> {
    let dir = image.parent()?;
    let dir_name = dir.file_name()?.to_str()?;
    if dir_name != "image" && !dir_name.starts_with("image_2") {
        return None;
    }
    let root = dir.parent()?;
    let ds = Dataset::open(root).ok()?;
    let f = ds.frame(id)?;
    Some(frame_input(ds.kind, f.clone(), spec))
}

fn frame_input(kind: DatasetKind, f: crate::io::FrameFiles, spec: &InputSpec) -> FrameInput {
    let calib = match kind {
        DatasetKind::DairV2xI => {
            CalibSource::Dair { intrinsic: f.calib, extrinsic: f.calib_extra, plane_above_road: spec.virtual_lidar_height }
        }
        DatasetKind::Rope3d => CalibSource::Rope3d { calib: f.calib, denorm: f.calib_extra },
    };
    FrameInput { id: f.id, image: f.image, calib, label: f.label }
}

/// Opens a dataset root, checking the folders its layout needs
/// ([`Dataset::open_checked`]).
pub fn open_dataset(root: &Path, need_labels: bool) -> Result<Dataset> {
    Ok(Dataset::open_checked(root, need_labels)?)
}

fn plan_root(root: &Path, spec: &InputSpec, group: &str) -> Result<Vec<Planned>> {
    let ds = open_dataset(root, spec.need_labels)?;
    let mut out = Vec::new();
    match &spec.ids {
        Some(ids) => {
            for id in ids {
                let input = match ds.frame(id) {
                    Some(f) if spec.need_labels && f.label.is_none() => {
                        Err(format!("{}: no label file", expected_label(&ds, id).display()))
                    }
                    Some(f) => Ok(frame_input(ds.kind, f.clone(), spec)),
                    None => Err(describe_missing_frame(&ds, id)),
                };
                out.push(Planned { id: id.clone(), group: group.to_string(), input });
            }
        }
        None => {
            let mut unlabelled = 0;
            for f in ds.frames() {
                if spec.need_labels && f.label.is_none() {
                    unlabelled += 1;
                    continue;
                }
                out.push(Planned { id: f.id.clone(), group: group.to_string(), input: Ok(frame_input(ds.kind, f.clone(), spec)) });
            }
            if unlabelled > 0 {
                log::warn!("{}: {unlabelled} frame(s) have no label file and are left out", root.display());
            }
            if out.is_empty() {
                bail!("{}: no frame has a label file", root.display());
            }
            let images = count_images(&ds);
            if images > ds.len() {
                log::warn!("{}: {} image(s) have no complete calibration and are left out", root.display(), images - ds.len());
            }
        }
    }
    Ok(out)
}

fn count_images(ds: &Dataset) -> usize {
    let dirs: Vec<PathBuf> = match ds.kind {
        DatasetKind::DairV2xI => vec![ds.root.join("image")],
        DatasetKind::Rope3d => ["", "training", "validation"].iter().map(|s| ds.root.join(s).join("image_2")).collect(),
    };
    dirs.iter()
        .filter_map(|d| std::fs::read_dir(d).ok())
        .flat_map(|e| e.flatten())
        .filter(|e| {
            e.path()
                .extension()
                .and_then(|x| x.to_str())
                .is_some_and(|x| crate::io::IMAGE_EXTENSIONS.iter().any(|k| x.eq_ignore_ascii_case(k)))
        })
        .count()
}

fn expected_label(ds: &Dataset, id: &str) -> PathBuf {
    match ds.kind {
        DatasetKind::DairV2xI => ds.root.join("label/camera").join(format!("{id}.json")),
        DatasetKind::Rope3d => ds.root.join("label_2").join(format!("{id}.txt")),
    }
}

/// Names the files a frame id would need and which of them are missing.
fn describe_missing_frame(ds: &Dataset, id: &str) -> String {
    let need: Vec<PathBuf> = match ds.kind {
        DatasetKind::DairV2xI => vec![
            ds.root.join("image").join(format!("{id}.jpg")),
            ds.root.join("calib/camera_intrinsic").join(format!("{id}.json")),
            ds.root.join("calib/virtuallidar_to_camera").join(format!("{id}.json")),
        ],
        DatasetKind::Rope3d => {
            let split = ["", "training", "validation"]
                .iter()
                .map(|s| ds.root.join(s))
                .find(|d| d.join("calib").join(format!("{id}.txt")).is_file())
                .unwrap_or_else(|| ds.root.clone());
            vec![
                split.join("image_2").join(format!("{id}.jpg")),
                split.join("calib").join(format!("{id}.txt")),
                split.join("denorm").join(format!("{id}.txt")),
            ]
        }
    };
    let missing: Vec<String> = need.iter().filter(|p| !p.is_file()).map(|p| p.display().to_string()).collect();
    if missing.is_empty() {
        format!("not a frame of {}", ds.root.display())
    } else {
        format!("missing {}", missing.join(", "))
    }
}

/// A frame ready for the network and the drawings.
pub struct LoadedFrame {
    pub image: RgbImage,
    /// The calibration as it applies to `image` (scaled when the image is a
    /// downscaled copy, see [`fit_calibration`]).
    pub calib: Calib,
    /// Image scale relative to the calibrated frame (1 when they match).
    pub scale: f64,
    /// The calibration as read, for label files, whose pixel boxes are in
    /// the calibrated frame.
    pub file_calib: Calib,
    /// The size of the calibrated frame.
    pub file_size: (u32, u32),
}

/// Reads a frame's calibration and image and checks they belong together.
pub fn load_frame(f: &FrameInput) -> Result<LoadedFrame> {
    let calib = f.calib.read()?;
    let image = load_rgb(&f.image)?;
    let (fitted, scale) = fit_calibration(&calib, image.dimensions(), &f.image, f.calib.primary())?;
    let native = calib.frame_size().unwrap_or(NATIVE_SIZE);
    if scale != 1.0 {
        log::debug!(
            "{}: {}×{} image, a {scale:.4}× copy of a {}×{} frame; intrinsics scaled to match",
            f.image.display(),
            image.width(),
            image.height(),
            native.0,
            native.1
        );
    }
    let file_size = if scale == 1.0 { image.dimensions() } else { native };
    Ok(LoadedFrame { image, calib: fitted, scale, file_calib: calib, file_size })
}
