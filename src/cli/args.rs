//! The command line, defined once: every command, option and help text comes
//! from these types (clap derive), so usage, errors and parsing cannot drift.
//! Usage errors exit with [`super::EXIT_FATAL`] (clap's own code 2), help and
//! version with [`super::EXIT_OK`].

use std::path::PathBuf;

use clap::{Args, Parser, Subcommand, ValueEnum};

use super::eval::BenchmarkKind;
use super::frames::InputSpec;
use crate::gpu::GpuOptions;
use crate::io::bevheight::Protocol;

#[derive(Debug, Parser)]
#[command(
    name = "heightformer",
    version,
    about = "Roadside monocular 3D object detection (HeightFormer / BEVHeight) on wgpu",
    after_help = "`heightformer COMMAND --help` describes a command.\n\
                  Exit status: 0 ok, 1 some frames failed (the others were processed), 2 nothing could run.",
    arg_required_else_help = true
)]
pub struct Cli {
    #[command(subcommand)]
    pub command: Command,
}

#[derive(Debug, Subcommand)]
pub enum Command {
    /// Run the network, write labels and pictures
    Detect(DetectArgs),
    /// AP|R40 (DAIR-V2X-I) or AP|R40 + Rope score (Rope3D)
    Eval(EvalArgs),
    /// Draw a dataset's ground-truth boxes
    ///
    /// Draws each frame's ground-truth boxes on its image (DIR/vis/{id}.png) and in bird's-eye view
    /// (DIR/bev/{id}.png)
    Draw(DrawArgs),
    /// Compare every stage with a PyTorch stage dump
    ///
    /// Runs the engine on one image with capture on and compares every stage with a dump written by
    /// `python -m heightformer_ref.dump` for the same weights, image and calibration: shape, max abs error,
    /// relative L2 error, cosine similarity, pass/fail. Where the dump's JSON names a float64 run of the
    /// reference (`dump --float64`), each stage is judged against it instead: it passes when the engine's
    /// error is within 8× of the float32 reference's own (or under 1e-6). Exit status 1 when a stage fails.
    Diff(DiffArgs),
    /// The GPU adapter the engine would use
    Info,
    /// Every adapter this machine offers
    Adapters,
}

/// How much a command says.
#[derive(Debug, Clone, Copy, Default, Args)]
pub struct Verbosity {
    /// Errors only, no progress bar
    #[arg(short, long)]
    pub quiet: bool,
    /// More detail (-vv: also wgpu)
    #[arg(short, long, action = clap::ArgAction::Count)]
    pub verbose: u8,
}

/// Which GPU adapter runs the engine.
#[derive(Debug, Clone, Default, Args)]
pub struct AdapterArgs {
    /// GPU adapter whose name contains NAME (e.g. nvidia, llvmpipe)
    #[arg(long, value_name = "NAME")]
    pub adapter: Option<String>,
    /// CPU adapters only (lavapipe)
    #[arg(long)]
    pub cpu: bool,
}

impl AdapterArgs {
    /// The environment's defaults with these choices on top.
    pub fn gpu_options(&self) -> GpuOptions {
        let mut gpu = GpuOptions::from_env();
        if let Some(a) = &self.adapter {
            gpu.adapter_filter = Some(a.clone());
        }
        gpu.cpu_only |= self.cpu;
        gpu
    }
}

/// The calibration of a single image, and the height-reference options.
#[derive(Debug, Clone, Default, Args)]
pub struct CalibArgs {
    /// Calibration of an image: DAIR-V2X-I camera_intrinsic JSON, Rope3D calib
    /// text (with --denorm) or KITTI calib text
    #[arg(long, value_name = "FILE")]
    pub calib: Option<PathBuf>,
    /// DAIR-V2X-I virtuallidar_to_camera JSON (found beside the intrinsic file
    /// when omitted)
    #[arg(long, value_name = "FILE")]
    pub extrinsic: Option<PathBuf>,
    /// Rope3D ground plane
    #[arg(long, value_name = "FILE")]
    pub denorm: Option<PathBuf>,
    /// DAIR-V2X-I: height of the virtual-LiDAR z = 0 plane above the road, for
    /// a model whose heights are measured from the road (Rope3D convention);
    /// see the README's reference planes
    #[arg(long, value_name = "M", allow_negative_numbers = true)]
    pub virtual_lidar_height: Option<f64>,
}

impl CalibArgs {
    fn input_spec(&self, paths: Vec<PathBuf>) -> InputSpec {
        InputSpec {
            paths,
            calib: self.calib.clone(),
            extrinsic: self.extrinsic.clone(),
            denorm: self.denorm.clone(),
            virtual_lidar_height: self.virtual_lidar_height,
            ..InputSpec::default()
        }
    }
}

/// `--backend`: what computes the network.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, ValueEnum)]
pub enum BackendArg {
    /// The WGSL engine on the GPU (lavapipe on a machine without one)
    #[default]
    Engine,
    /// onnxruntime on the CPU, on the export's model.onnx (a build with
    /// `--features onnxruntime`; the library from ORT_DYLIB_PATH or the venv)
    Onnxruntime,
}

impl From<BackendArg> for crate::model::Backend {
    fn from(b: BackendArg) -> crate::model::Backend {
        match b {
            BackendArg::Engine => crate::model::Backend::Engine,
            BackendArg::Onnxruntime => crate::model::Backend::OnnxRuntime,
        }
    }
}

/// `--protocol`: which label conventions a run follows.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, ValueEnum)]
pub enum ProtocolArg {
    /// Exact camera-frame headings, every box
    #[default]
    #[value(alias = "default")]
    Heightformer,
    /// BEVHeight's converters and result writer: score > 0.45, its class map,
    /// ry = pi/2 - yaw, 2D boxes clipped to 1920x1080, 4 decimals
    Bevheight,
}

impl From<ProtocolArg> for Protocol {
    fn from(p: ProtocolArg) -> Protocol {
        match p {
            ProtocolArg::Heightformer => Protocol::Heightformer,
            ProtocolArg::Bevheight => Protocol::Bevheight,
        }
    }
}

/// `--format`: the benchmark to score with.
#[derive(Debug, Clone, Copy, PartialEq, Eq, ValueEnum)]
pub enum FormatArg {
    /// DAIR-V2X-I: AP|R40 per class
    #[value(alias = "dair-v2x-i", alias = "dair-v2x")]
    Dair,
    /// Rope3D: AP|R40 and the Rope score
    #[value(alias = "rope")]
    Rope3d,
}

impl From<FormatArg> for BenchmarkKind {
    fn from(f: FormatArg) -> BenchmarkKind {
        match f {
            FormatArg::Dair => BenchmarkKind::Dair,
            FormatArg::Rope3d => BenchmarkKind::Rope3d,
        }
    }
}

/// A score threshold: a number in [0, 1].
fn score(s: &str) -> Result<f32, String> {
    let v: f64 = s.parse().map_err(|_| format!("`{s}` is not a number"))?;
    if !(0.0..=1.0).contains(&v) {
        return Err(format!("{v} is not a score in [0, 1]"));
    }
    Ok(v as f32)
}

/// `--ids`: a file with one id per line, or ids separated by commas.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct Ids(pub Vec<String>);

fn ids(s: &str) -> Result<Ids, String> {
    super::frames::parse_ids(s).map(Ids).map_err(|e| format!("{e:#}"))
}

#[derive(Debug, Args)]
#[command(after_help = "Outputs under --out (per input when several are given):\n  \
                        label_2/{id}.txt  label_json/{id}.json  vis/{id}.png  bev/{id}.png  summary.json")]
pub struct DetectArgs {
    /// Dataset roots (DAIR-V2X-I or Rope3D layout, recognised from their
    /// folders) or image files; without INPUT the shipped model runs on the
    /// shipped samples (samples/dair, samples/rope3d)
    #[arg(value_name = "INPUT")]
    pub inputs: Vec<PathBuf>,
    #[command(flatten)]
    pub calib: CalibArgs,
    /// KITTI: camera height above the road [default: 1.65]
    #[arg(long, value_name = "M", allow_negative_numbers = true)]
    pub camera_height: Option<f64>,
    /// Only these frames of the dataset root(s): a file with one id per line, or a,b,c
    #[arg(long, value_name = "FILE|a,b,c", value_parser = ids)]
    pub ids: Option<Ids>,
    /// Model folder with manifest.json + model.safetensors [default: weights/heightformer-tiny-synth]
    #[arg(long, value_name = "DIR")]
    pub weights: Option<PathBuf>,
    /// Output folder
    #[arg(short, long, value_name = "DIR", default_value = "heightformer-out")]
    pub out: PathBuf,
    /// Leave out boxes scoring below S (0: all the model returns)
    #[arg(long, value_name = "S", default_value = "0", value_parser = score, allow_negative_numbers = true)]
    pub score_threshold: f32,
    /// Draw only boxes scoring at least S
    #[arg(long, value_name = "S", default_value = "0.3", value_parser = score, allow_negative_numbers = true)]
    pub draw_threshold: f32,
    /// Write label files only
    #[arg(long)]
    pub no_pictures: bool,
    /// label_2 conventions
    #[arg(long, value_name = "P", value_enum, default_value_t)]
    pub protocol: ProtocolArg,
    /// What computes the network (the same pre- and post-processing either way)
    #[arg(long, value_name = "B", value_enum, default_value_t)]
    pub backend: BackendArg,
    #[command(flatten)]
    pub adapter: AdapterArgs,
    #[command(flatten)]
    pub verbosity: Verbosity,
}

impl DetectArgs {
    /// The inputs as planned by [`super::frames::plan`], for `paths`.
    pub fn input_spec(&self, paths: Vec<PathBuf>) -> InputSpec {
        InputSpec { camera_height: self.camera_height, ids: self.ids.clone().map(|i| i.0), ..self.calib.input_spec(paths) }
    }
}

#[derive(Debug, Args)]
pub struct EvalArgs {
    /// Predictions: DIR/label_2/{id}.txt (KITTI + score) or DIR/{id}.txt, else
    /// DIR/label_json/{id}.json (DAIR-V2X-I objects with score)
    #[arg(long, value_name = "DIR")]
    pub pred: PathBuf,
    /// Dataset root with ground truth (DAIR-V2X-I or Rope3D layout)
    #[arg(long, value_name = "ROOT")]
    pub gt: PathBuf,
    /// Benchmark [default: the layout of ROOT]
    #[arg(long, value_enum)]
    pub format: Option<FormatArg>,
    /// Only these frames: a file with one id per line, or a,b,c
    #[arg(long, value_name = "FILE|a,b,c", value_parser = ids)]
    pub ids: Option<Ids>,
    /// JSON report [default: DIR/report.json]
    #[arg(long, value_name = "FILE")]
    pub out: Option<PathBuf>,
    /// Also write the boxes as scored (camera frame, KITTI lines):
    /// DIR/gt/{id}.txt and DIR/det/{id}.txt
    #[arg(long, value_name = "DIR")]
    pub write_scored: Option<PathBuf>,
    /// Ground truth converted as BEVHeight's converters do and its classes
    /// (DAIR: Car, Pedestrian, Cyclist; Rope3D: Car, Bus) with `bevheight`;
    /// predictions from `detect --protocol bevheight`
    #[arg(long, value_name = "P", value_enum, default_value_t)]
    pub protocol: ProtocolArg,
    #[command(flatten)]
    pub verbosity: Verbosity,
}

#[derive(Debug, Args)]
pub struct DrawArgs {
    /// Dataset roots (as --gt)
    #[arg(value_name = "ROOT")]
    pub roots: Vec<PathBuf>,
    /// Dataset root with ground truth
    #[arg(long, value_name = "ROOT", required_unless_present = "roots")]
    pub gt: Option<PathBuf>,
    /// Only these frames: a file with one id per line, or a,b,c
    #[arg(long, value_name = "FILE|a,b,c", value_parser = ids)]
    pub ids: Option<Ids>,
    /// Output folder
    #[arg(short, long, value_name = "DIR")]
    pub out: PathBuf,
    #[command(flatten)]
    pub verbosity: Verbosity,
}

#[derive(Debug, Args)]
pub struct DiffArgs {
    /// Model folder with manifest.json + model.safetensors
    #[arg(long, value_name = "DIR")]
    pub weights: PathBuf,
    /// The image the dump was made from
    #[arg(long, value_name = "FILE")]
    pub image: PathBuf,
    #[command(flatten)]
    pub calib: CalibArgs,
    /// The reference's stage dump
    #[arg(long, value_name = "DUMP.safetensors", required_unless_present = "against_onnxruntime")]
    pub reference: Option<PathBuf>,
    /// The backend compared with the dump (onnxruntime shows only the head
    /// outputs and the boxes)
    #[arg(long, value_name = "B", value_enum, default_value_t, conflicts_with = "against_onnxruntime")]
    pub backend: BackendArg,
    /// Compare the engine with onnxruntime on the same weights and frame
    /// (head outputs and boxes) instead of with a dump
    #[arg(long, conflicts_with = "reference")]
    pub against_onnxruntime: bool,
    /// Relative L2 error allowed per stage
    #[arg(long, value_name = "T", default_value_t = crate::model::diff::STAGE_TOL)]
    pub tolerance: f64,
    #[command(flatten)]
    pub adapter: AdapterArgs,
    #[command(flatten)]
    pub verbosity: Verbosity,
}

impl DiffArgs {
    pub fn input_spec(&self) -> InputSpec {
        self.calib.input_spec(vec![self.image.clone()])
    }
}

#[cfg(test)]
mod tests {
    use clap::CommandFactory;

    use super::*;

    #[test]
    fn the_definition_is_consistent() {
        Cli::command().debug_assert();
    }

    #[test]
    fn options_parse_into_their_types() {
        let c =
            Cli::try_parse_from(["heightformer", "detect", "a", "b", "--ids", "1,2", "-o", "x", "--protocol", "bevheight", "-vv"]).unwrap();
        let Command::Detect(d) = c.command else { panic!() };
        assert_eq!(d.inputs, [PathBuf::from("a"), PathBuf::from("b")]);
        assert_eq!(d.ids, Some(Ids(vec!["1".into(), "2".into()])));
        assert_eq!(
            (d.out, d.protocol, d.verbosity.verbose, d.score_threshold, d.draw_threshold),
            ("x".into(), ProtocolArg::Bevheight, 2, 0.0, 0.3)
        );
        let e = Cli::try_parse_from(["heightformer", "detect", "--score-threshold", "1.5"]).unwrap_err().to_string();
        assert!(e.contains("--score-threshold") && e.contains("not a score in [0, 1]"), "{e}");
        let e = Cli::try_parse_from(["heightformer", "eval", "--gt", "g"]).unwrap_err().to_string();
        assert!(e.contains("--pred"), "{e}");
        assert!(Cli::try_parse_from(["heightformer", "draw", "r", "--out", "o"]).is_ok());
        assert!(Cli::try_parse_from(["heightformer", "draw", "--out", "o"]).is_err());
        let c = Cli::try_parse_from([
            "heightformer",
            "diff",
            "--weights",
            "w",
            "--image",
            "i",
            "--reference",
            "r",
            "--virtual-lidar-height",
            "-1.5",
        ])
        .unwrap();
        let Command::Diff(d) = c.command else { panic!() };
        assert_eq!(d.calib.virtual_lidar_height, Some(-1.5));
    }
}
