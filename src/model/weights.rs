//! `weights/<name>/{manifest.json, model.safetensors}`: the layer list, the
//! architecture config, and the tensors, each checked against the manifest
//! before anything runs.

use std::collections::HashMap;
use std::path::{Path, PathBuf};

use serde::Deserialize;

use super::config::ModelConfig;
use super::ModelError;
use crate::gpu::{Gpu, Tensor};
use crate::ops::Act;

pub const FORMAT: &str = "heightformer.weights";
pub const FORMAT_VERSION: u64 = 1;

#[derive(Debug, Clone, Deserialize)]
pub struct TensorRef {
    pub key: String,
    pub shape: Vec<usize>,
    #[serde(default = "f32_name")]
    pub dtype: String,
}

fn f32_name() -> String {
    "f32".into()
}

#[derive(Debug, Clone, Deserialize)]
pub struct Layer {
    pub name: String,
    pub op: String,
    #[serde(default)]
    pub attrs: serde_json::Value,
    #[serde(default)]
    pub tensors: HashMap<String, TensorRef>,
    #[serde(default)]
    pub folded_bn: bool,
    #[serde(default)]
    pub activation: Option<String>,
}

impl Layer {
    /// A pair attribute such as `stride: [2, 2]`.
    pub fn pair(&self, key: &str) -> Result<[usize; 2], ModelError> {
        let v = self.attrs.get(key).ok_or_else(|| self.bad(format!("missing attribute `{key}`")))?;
        let arr: Vec<usize> = serde_json::from_value(v.clone()).map_err(|e| self.bad(format!("attribute `{key}`: {e}")))?;
        match arr.as_slice() {
            [a, b] => Ok([*a, *b]),
            [a] => Ok([*a, *a]),
            _ => Err(self.bad(format!("attribute `{key}` must be one or two integers"))),
        }
    }
    pub fn int(&self, key: &str) -> Result<usize, ModelError> {
        self.attrs
            .get(key)
            .and_then(|v| v.as_u64())
            .map(|v| v as usize)
            .ok_or_else(|| self.bad(format!("missing integer attribute `{key}`")))
    }
    pub fn float(&self, key: &str) -> Result<f64, ModelError> {
        self.attrs.get(key).and_then(|v| v.as_f64()).ok_or_else(|| self.bad(format!("missing number attribute `{key}`")))
    }
    pub fn act(&self) -> Result<Act, ModelError> {
        match self.activation.as_deref() {
            None | Some("none") => Ok(Act::None),
            Some("relu") => Ok(Act::Relu),
            Some("sigmoid") => Ok(Act::Sigmoid),
            Some("gelu") => Ok(Act::Gelu),
            Some(other) => Err(self.bad(format!("unknown activation `{other}`"))),
        }
    }
    pub fn expect_op(&self, op: &str) -> Result<(), ModelError> {
        if self.op != op {
            return Err(self.bad(format!("expected a `{op}` layer, the manifest says `{}`", self.op)));
        }
        Ok(())
    }
    fn bad(&self, detail: String) -> ModelError {
        ModelError::Layer { layer: self.name.clone(), detail }
    }
}

#[derive(Debug, Deserialize)]
struct Manifest {
    format: String,
    format_version: u64,
    name: String,
    config: serde_json::Value,
    layers: Vec<Layer>,
}

/// Host copies of every tensor, indexed by layer; uploads on request.
pub struct Weights {
    pub dir: PathBuf,
    pub name: String,
    pub config: ModelConfig,
    layers: HashMap<String, Layer>,
    order: Vec<String>,
    data: HashMap<String, (Vec<usize>, Vec<f32>)>,
}

fn read(path: &Path) -> Result<Vec<u8>, ModelError> {
    std::fs::read(path).map_err(|e| ModelError::Io { path: path.to_path_buf(), detail: e.to_string() })
}

/// `manifest.json` read and checked: the manifest and its validated config.
fn read_manifest(mpath: &Path) -> Result<(Manifest, ModelConfig), ModelError> {
    let bad = |detail: String| ModelError::Manifest { path: mpath.to_path_buf(), detail };
    let text = read(mpath)?;
    let mut m: Manifest = serde_json::from_slice(&text).map_err(|e| bad(format!("not a weights manifest: {e}")))?;
    if m.format != FORMAT {
        return Err(bad(format!("format is `{}`, expected `{FORMAT}`", m.format)));
    }
    if m.format_version != FORMAT_VERSION {
        return Err(bad(format!("format version {} is not supported (this engine reads {FORMAT_VERSION})", m.format_version)));
    }
    let config: ModelConfig = serde_json::from_value(m.config.take()).map_err(|e| bad(format!("config: {e}")))?;
    config.validate().map_err(bad)?;
    Ok((m, config))
}

impl Weights {
    /// The model's name and config from `dir/manifest.json` alone (for a
    /// backend that does not read the tensors).
    pub fn read_config(dir: &Path) -> Result<(String, ModelConfig), ModelError> {
        let (m, config) = read_manifest(&dir.join("manifest.json"))?;
        Ok((m.name, config))
    }

    /// Reads and validates `dir/manifest.json` and `dir/model.safetensors`.
    pub fn load(dir: &Path) -> Result<Weights, ModelError> {
        let mpath = dir.join("manifest.json");
        let tpath = dir.join("model.safetensors");
        let bad = |detail: String| ModelError::Manifest { path: mpath.clone(), detail };
        let (m, config) = read_manifest(&mpath)?;
        let bytes = read(&tpath)?;
        let st = safetensors::SafeTensors::deserialize(&bytes)
            .map_err(|e| ModelError::Manifest { path: tpath.clone(), detail: format!("not a safetensors file: {e}") })?;
        let mut data = HashMap::new();
        let mut layers = HashMap::new();
        let mut order = Vec::new();
        for l in m.layers {
            for (role, tr) in &l.tensors {
                // Both files are named: either may be the one that is wrong.
                let view = st
                    .tensor(&tr.key)
                    .map_err(|_| bad(format!("layer `{}`: tensor `{}` ({role}) is missing from {}", l.name, tr.key, tpath.display())))?;
                if view.dtype() != safetensors::Dtype::F32 || tr.dtype != "f32" {
                    return Err(bad(format!(
                        "layer `{}`: tensor `{}` is {:?} in {} (manifest: {}); only f32 is supported",
                        l.name,
                        tr.key,
                        view.dtype(),
                        tpath.display(),
                        tr.dtype
                    )));
                }
                if view.shape() != tr.shape.as_slice() {
                    return Err(bad(format!(
                        "layer `{}`: tensor `{}` has shape {:?} in {}, the manifest says {:?}",
                        l.name,
                        tr.key,
                        view.shape(),
                        tpath.display(),
                        tr.shape
                    )));
                }
                let vals: Vec<f32> = view.data().chunks_exact(4).map(|c| f32::from_le_bytes([c[0], c[1], c[2], c[3]])).collect();
                if vals.iter().any(|v| !v.is_finite()) {
                    return Err(ModelError::Manifest {
                        path: tpath.clone(),
                        detail: format!("layer `{}`: tensor `{}` holds NaN or infinite values", l.name, tr.key),
                    });
                }
                data.insert(tr.key.clone(), (tr.shape.clone(), vals));
            }
            for key in ["kernel", "stride", "dilation", "groups"] {
                if let Some(v) = l.attrs.get(key) {
                    let values: Vec<u64> = match v {
                        serde_json::Value::Array(a) => a.iter().map(|x| x.as_u64().unwrap_or(0)).collect(),
                        other => vec![other.as_u64().unwrap_or(0)],
                    };
                    if values.is_empty() || values.iter().any(|&x| x == 0 || x > 4096) {
                        return Err(bad(format!("layer `{}`: attribute `{key}` = {v}: expected whole numbers in 1..=4096", l.name)));
                    }
                }
            }
            order.push(l.name.clone());
            if layers.insert(l.name.clone(), l).is_some() {
                return Err(bad(format!("layer `{}` is listed twice", order.last().unwrap())));
            }
        }
        Ok(Weights { dir: dir.to_path_buf(), name: m.name, config, layers, order, data })
    }

    pub fn has(&self, layer: &str) -> bool {
        self.layers.contains_key(layer)
    }

    pub fn layer(&self, name: &str) -> Result<&Layer, ModelError> {
        self.layers
            .get(name)
            .ok_or_else(|| ModelError::Layer { layer: name.to_string(), detail: format!("not in the manifest of {}", self.dir.display()) })
    }

    /// Layer names in manifest order.
    pub fn names(&self) -> &[String] {
        &self.order
    }

    /// Host copy of a layer's tensor by role (`weight`, `bias`, ...).
    pub fn host(&self, layer: &str, role: &str) -> Result<(&[usize], &[f32]), ModelError> {
        let l = self.layer(layer)?;
        let tr = l.tensors.get(role).ok_or_else(|| ModelError::Layer { layer: layer.into(), detail: format!("has no `{role}` tensor") })?;
        let (s, d) = &self.data[&tr.key];
        Ok((s.as_slice(), d.as_slice()))
    }

    pub fn has_tensor(&self, layer: &str, role: &str) -> bool {
        self.layers.get(layer).is_some_and(|l| l.tensors.contains_key(role))
    }

    /// Uploads a layer's tensor.
    pub fn upload(&self, gpu: &Gpu, layer: &str, role: &str) -> Result<Tensor, ModelError> {
        let (s, d) = self.host(layer, role)?;
        Ok(gpu.upload(s, d)?)
    }
}
