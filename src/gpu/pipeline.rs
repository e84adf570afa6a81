//! Shader modules and compute pipelines, created once per kernel variant.
//!
//! A variant is an entry point plus WGSL `override` constants (activation,
//! transposes, tile choices). Shapes are never part of a variant: they travel
//! in each kernel's uniform parameter struct.

use std::collections::{HashMap, HashSet};
use std::sync::atomic::Ordering;
use std::sync::Mutex;

use super::{Gpu, GpuError, Result};

/// Invocations per workgroup of the one-dimensional kernels (`WG_1D` in
/// their WGSL, `linear_index` in `shaders/common.wgsl`).
pub const WG_1D: usize = 256;

/// Invocations per workgroup of the kernels whose grid is an output image
/// (columns in x, rows in y: `WG_ROW` in their WGSL, see `row_grid`).
pub const WG_ROW: usize = 64;

/// Shared by every kernel: activations and the one-dimensional index.
const COMMON_WGSL: &str = include_str!("../../shaders/common.wgsl");

/// A WGSL kernel compiled into the binary: its own file, and the parameter
/// struct it binds at group 0, binding 0, declared in Rust.
#[derive(Clone, Copy, Debug)]
pub struct ShaderSource {
    pub name: &'static str,
    /// The shader file's text (without the shared parts).
    pub body: &'static str,
    /// Shared WGSL this shader needs beyond `common.wgsl` (the subgroup
    /// helpers of the CPU drivers' kernels), put before the body.
    pub shared: &'static str,
    /// `struct Params { ... }`, generated from the Rust struct.
    pub params: fn() -> String,
}

impl ShaderSource {
    /// The module's full source: the shared WGSL, the constants taken from
    /// Rust, the parameter struct, then the shader's own text.
    pub fn wgsl(&self) -> String {
        format!(
            "{COMMON_WGSL}\nconst WG_1D: u32 = {WG_1D}u;\nconst WG_ROW: u32 = {WG_ROW}u;\n\n{}\n{}\n{}",
            (self.params)(),
            self.shared,
            self.body
        )
    }
}

/// Which pipeline to run: shader, entry point, override constants.
#[derive(Clone, Debug, PartialEq, Eq, Hash)]
pub struct KernelKey {
    pub shader: &'static str,
    pub entry: &'static str,
    pub constants: Vec<(&'static str, u32)>,
}

impl KernelKey {
    pub fn new(shader: &ShaderSource, entry: &'static str) -> Self {
        KernelKey { shader: shader.name, entry, constants: Vec::new() }
    }
    pub fn with(mut self, name: &'static str, value: u32) -> Self {
        self.constants.push((name, value));
        self
    }
}

impl std::fmt::Display for KernelKey {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(f, "{}::{}", self.shader, self.entry)?;
        for (k, v) in &self.constants {
            write!(f, "[{k}={v}]")?;
        }
        Ok(())
    }
}

#[derive(Default)]
pub(crate) struct PipelineCache {
    modules: Mutex<HashMap<&'static str, wgpu::ShaderModule>>,
    pipelines: Mutex<HashMap<KernelKey, wgpu::ComputePipeline>>,
    /// Kernels some submit has dispatched (and so compiled, on CPU drivers).
    dispatched: Mutex<HashSet<KernelKey>>,
}

impl PipelineCache {
    pub fn get(&self, gpu: &Gpu, src: &ShaderSource, key: &KernelKey) -> Result<wgpu::ComputePipeline> {
        if let Some(p) = self.pipelines.lock().unwrap().get(key) {
            return Ok(p.clone());
        }
        let module = self.module(gpu, src)?;
        let scope = gpu.device.push_error_scope(wgpu::ErrorFilter::Validation);
        let label = key.to_string();
        let started = std::time::Instant::now();
        let pipeline = create_pipeline(&gpu.device, &module, key, Some(&label));
        if let Some(e) = pollster::block_on(scope.pop()) {
            return Err(GpuError::Shader { name: label, message: e.to_string() });
        }
        gpu.counters.pipelines_created.fetch_add(1, Ordering::Relaxed);
        // CPU drivers compile at the first dispatch, not here.
        log::debug!("pipeline {label}: created in {:.0} ms", started.elapsed().as_secs_f64() * 1e3);
        self.pipelines.lock().unwrap().insert(key.clone(), pipeline.clone());
        Ok(pipeline)
    }

    /// Whether no submit has dispatched this kernel yet.
    pub fn is_new(&self, key: &KernelKey) -> bool {
        !self.dispatched.lock().unwrap().contains(key)
    }

    /// Records that a submit has dispatched (and finished) these kernels.
    pub fn mark_dispatched<'k>(&self, keys: impl Iterator<Item = &'k KernelKey>) {
        self.dispatched.lock().unwrap().extend(keys.cloned());
    }

    fn module(&self, gpu: &Gpu, src: &ShaderSource) -> Result<wgpu::ShaderModule> {
        if let Some(m) = self.modules.lock().unwrap().get(src.name) {
            return Ok(m.clone());
        }
        let scope = gpu.device.push_error_scope(wgpu::ErrorFilter::Validation);
        let module = create_module(&gpu.device, src, gpu.checked_shaders);
        if let Some(e) = pollster::block_on(scope.pop()) {
            return Err(GpuError::Shader { name: src.name.to_string(), message: e.to_string() });
        }
        self.modules.lock().unwrap().insert(src.name, module.clone());
        Ok(module)
    }
}

/// `src` compiled on `device`, with wgpu's per-access bounds checks only
/// where `checked` (the compile-ahead helpers build the same code this way).
pub(crate) fn create_module(device: &wgpu::Device, src: &ShaderSource, checked: bool) -> wgpu::ShaderModule {
    let desc = wgpu::ShaderModuleDescriptor { label: Some(src.name), source: wgpu::ShaderSource::Wgsl(src.wgsl().into()) };
    if checked {
        device.create_shader_module(desc)
    } else {
        // SAFETY: every dispatch is sized on the host from the shapes of the
        // tensors it binds (see each op's checks), and every shader guards
        // its indices against the sizes in its parameter struct, so no access
        // leaves its binding; dropping wgpu's per-access clamps is what makes
        // the inner loops vectorise on CPU drivers. (The compile-ahead
        // helpers run none of their pipelines' workgroups.)
        unsafe { device.create_shader_module_trusted(desc, wgpu::ShaderRuntimeChecks::unchecked()) }
    }
}

/// `key`'s pipeline from `module`, its bind group layout derived from the shader.
pub(crate) fn create_pipeline(
    device: &wgpu::Device,
    module: &wgpu::ShaderModule,
    key: &KernelKey,
    label: Option<&str>,
) -> wgpu::ComputePipeline {
    let constants: Vec<(&str, f64)> = key.constants.iter().map(|(k, v)| (*k, *v as f64)).collect();
    device.create_compute_pipeline(&wgpu::ComputePipelineDescriptor {
        label,
        layout: None,
        module,
        entry_point: Some(key.entry),
        compilation_options: wgpu::PipelineCompilationOptions { constants: &constants, zero_initialize_workgroup_memory: false },
        cache: None,
    })
}
