//! The second backend: onnxruntime on the CPU, running the reference's ONNX
//! graph of the same weights (`model.onnx` beside `manifest.json`, written by
//! `python -m heightformer_ref.export`). Pre-processing, camera inputs,
//! decoding and NMS are the engine's own, so the two backends differ only in
//! the network between the normalised image and the head outputs.
//!
//! The onnxruntime library is loaded at run time: `ORT_DYLIB_PATH`, else the
//! `onnxruntime` wheel of the Python venv (`.venv/`) in the current directory
//! or the source tree. Nothing is downloaded at build time.

use std::path::{Path, PathBuf};
use std::sync::OnceLock;

use ort::session::{Session, SessionInputValue};
use ort::value::TensorRef;

use crate::gpu::Captured;
use crate::model::{lift, CameraInputs, FrameOutput, ModelConfig, ModelError, Weights};

/// The graph's file name in a weights folder.
pub const ONNX_FILE: &str = "model.onnx";

/// The graph's inputs after the image, in order (see `heightformer_ref.onnx_export`).
/// The graph's inputs after `image`: the camera matrices of the height net's
/// camera vector, and the frustum's ego positions (f64, computed here once
/// per camera, as the engine does).
const CAMERA_INPUTS: [&str; 5] = ["intrin", "ida", "sensor2ego", "bda", "geometry"];

fn err(what: &str, detail: impl std::fmt::Display) -> ModelError {
    ModelError::Input { what: what.into(), detail: detail.to_string() }
}

/// Where the onnxruntime shared library is: `ORT_DYLIB_PATH`, else a venv's wheel.
pub fn library_path() -> Result<PathBuf, ModelError> {
    if let Some(p) = std::env::var_os("ORT_DYLIB_PATH") {
        let p = PathBuf::from(p);
        return if p.is_file() { Ok(p) } else { Err(err("onnxruntime", format!("ORT_DYLIB_PATH={}: no such file", p.display()))) };
    }
    let roots = [std::env::current_dir().ok(), Some(PathBuf::from(env!("CARGO_MANIFEST_DIR")))];
    for root in roots.iter().flatten() {
        let lib = root.join(".venv/lib");
        let Ok(pythons) = std::fs::read_dir(&lib) else { continue };
        for py in pythons.flatten() {
            let capi = py.path().join("site-packages/onnxruntime/capi");
            let Ok(files) = std::fs::read_dir(&capi) else { continue };
            let mut libs: Vec<PathBuf> = files
                .flatten()
                .map(|f| f.path())
                .filter(|p| p.file_name().is_some_and(|n| n.to_string_lossy().starts_with("libonnxruntime.so")))
                .collect();
            libs.sort();
            if let Some(l) = libs.pop() {
                return Ok(l);
            }
        }
    }
    Err(err(
        "onnxruntime",
        "library not found: set ORT_DYLIB_PATH to libonnxruntime.so (e.g. from `pip install onnxruntime`, in \
         site-packages/onnxruntime/capi/), or create the venv with python/setup_venv.sh",
    ))
}

/// The process's one onnxruntime environment (the library allows no second).
fn environment() -> Result<&'static ort::environment::Environment, ModelError> {
    static ENV: OnceLock<Result<ort::environment::Environment, String>> = OnceLock::new();
    let env = ENV.get_or_init(|| {
        let path = library_path().map_err(|e| e.to_string())?;
        let builder = ort::init_from(&path).map_err(|e| format!("onnxruntime: cannot load {}: {e}", path.display()))?;
        builder.with_name("heightformer").build().map_err(|e| format!("onnxruntime: {e}"))
    });
    env.as_ref().map_err(|e| err("onnxruntime", e))
}

/// A weights folder's ONNX graph in an onnxruntime session.
pub struct OnnxNetwork {
    session: Session,
    pub config: ModelConfig,
    pub name: String,
    /// The graph's output names, in order.
    outputs: Vec<String>,
    /// The last camera and its frustum geometry (boxed: the network sits in
    /// an enum beside the engine's).
    geometry: Option<Box<(CameraInputs, Vec<f64>)>>,
}

impl OnnxNetwork {
    /// `threads`: onnxruntime's intra-op threads (all cores when `None`).
    pub fn load(dir: &Path, threads: Option<usize>) -> Result<OnnxNetwork, ModelError> {
        let (name, config) = Weights::read_config(dir)?;
        let path = dir.join(ONNX_FILE);
        if !path.is_file() {
            return Err(ModelError::Io {
                path,
                detail: format!(
                    "not found: the onnxruntime backend runs the export's ONNX graph (write it with \
                     `python -m heightformer_ref.onnx_export --weights {0} --out {0}/{ONNX_FILE}`)",
                    dir.display()
                ),
            });
        }
        let env = environment()?;
        let threads = threads.unwrap_or_else(|| std::thread::available_parallelism().map(|n| n.get()).unwrap_or(1));
        let bad = |e: &dyn std::fmt::Display| ModelError::Manifest { path: path.clone(), detail: format!("onnxruntime: {e}") };
        let session = Session::builder(env)
            .map_err(|e| bad(&e))?
            .with_intra_threads(threads)
            .map_err(|e| bad(&e))?
            .commit_from_file(&path)
            .map_err(|e| bad(&e))?;
        let inputs: Vec<&str> = session.inputs().iter().map(|i| i.name()).collect();
        let want: Vec<&str> = std::iter::once("image").chain(CAMERA_INPUTS).collect();
        if inputs != want {
            return Err(ModelError::Manifest {
                detail: format!(
                    "graph inputs are {inputs:?}, expected {want:?} (a graph from another version: write it again with \
                     `python -m heightformer_ref.onnx_export --weights {0} --out {1}`)",
                    dir.display(),
                    path.display()
                ),
                path,
            });
        }
        let outputs: Vec<String> = session.outputs().iter().map(|o| o.name().to_string()).collect();
        if let Some(o) = outputs.iter().find(|o| !o.starts_with("head.")) {
            return Err(ModelError::Manifest { path, detail: format!("graph output `{o}` is not a head output (head.<task>.<output>)") });
        }
        Ok(OnnxNetwork { session, config, name, outputs, geometry: None })
    }

    /// One frame: the preprocessed input [1, 3, H, W] and the camera inputs
    /// in, the head outputs (as `captured`, named as the engine's stages) and
    /// the boxes out.
    pub fn run(&mut self, input: &[f32], cam: &CameraInputs, capture: bool) -> Result<FrameOutput, ModelError> {
        let (h, w) = (self.config.image.height, self.config.image.width);
        if input.len() != 3 * h * w {
            return Err(err("network input", format!("{} values, expected 3×{h}×{w}", input.len())));
        }
        let flat = |m: &[[f32; 4]; 4]| -> Vec<f32> { m.iter().flatten().copied().collect() };
        let mats = [flat(&cam.intrin), flat(&cam.ida), flat(&cam.sensor2ego), flat(&cam.bda)];
        let run_err = |e: ort::Error| err("onnxruntime", e);
        let mut feed = vec![TensorRef::from_array_view(([1usize, 3, h, w], input)).map_err(run_err)?];
        for m in &mats {
            feed.push(TensorRef::from_array_view(([1usize, 4, 4], m.as_slice())).map_err(run_err)?);
        }
        if self.geometry.as_ref().map(|g| &g.0 != cam).unwrap_or(true) {
            self.geometry = Some(Box::new((cam.clone(), lift::geometry(&self.config, cam))));
        }
        let geometry = &self.geometry.as_ref().expect("set above").1;
        let (fh, fw) = self.config.feature_hw();
        let gshape = [1usize, self.config.height_bins.num, fh, fw, 3];
        let mut values: Vec<SessionInputValue<'_>> = feed.into_iter().map(Into::into).collect();
        values.push(TensorRef::from_array_view((gshape, geometry.as_slice())).map_err(run_err)?.into());
        let result = self.session.run(values.as_slice()).map_err(run_err)?;
        let mut captured = Captured::default();
        for name in &self.outputs {
            let (shape, data) = result[name.as_str()].try_extract_tensor::<f32>().map_err(run_err)?;
            let shape: Vec<usize> = shape.iter().map(|&d| d as usize).collect();
            captured.tensors.push((name.clone(), shape, data.to_vec()));
        }
        drop(result);
        FrameOutput::decode(&self.config, captured, capture)
    }

    /// One line for logs: the library's version.
    pub fn describe_library() -> String {
        library_path().map(|p| format!("onnxruntime ({}, CPU)", p.display())).unwrap_or_else(|_| "onnxruntime (CPU)".into())
    }
}
