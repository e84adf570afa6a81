//! Adapter choice and the device handle every op works through.

use std::sync::atomic::{AtomicU64, Ordering};
use std::sync::{Arc, Mutex};

use super::pipeline::PipelineCache;
use super::pool::BufferPool;
use super::warm::WarmDevice;
use super::{GpuError, Result};

/// How to choose the adapter. `from_env` reads:
/// - `HEIGHTFORMER_ADAPTER`: case-insensitive substring of the adapter name
///   ("llvmpipe" for lavapipe, "nvidia", "radv", ...);
/// - `HEIGHTFORMER_CPU=1`: only CPU adapters (lavapipe);
/// - `HEIGHTFORMER_NO_FLOAT_ATOMICS=1`: ignore native float atomics and use the
///   compare-exchange fallback even where the adapter offers them;
/// - `HEIGHTFORMER_TUNING=cpu|gpu`: kernel variants ([`Tuning`]) other than
///   those of the adapter's kind (for comparisons);
/// - `HEIGHTFORMER_CHECKED_SHADERS=1`: keep wgpu's per-access bounds checks in
///   shaders (slower; every kernel is sized on the host, so they are off by default);
/// - `HEIGHTFORMER_WINOGRAD=4|off`: Winograd F(4×4, 3×3) for 3×3 layers at
///   stride 1 under CPU tuning, or the direct kernel ([`Winograd`]);
/// - `HEIGHTFORMER_WARM=off`: on CPU drivers, no second device compiling a
///   first frame's kernels ahead of it (`gpu::warm`).
#[derive(Clone, Debug, Default)]
pub struct GpuOptions {
    pub adapter_filter: Option<String>,
    pub cpu_only: bool,
    pub disable_float_atomics: bool,
    pub checked_shaders: bool,
    /// Kernel variants to use; by default those of the adapter's kind.
    pub tuning: Option<Tuning>,
    /// Winograd for 3×3 layers under CPU tuning; by default F(4×4, 3×3).
    pub winograd: Option<Winograd>,
    /// On CPU drivers, compile a first frame's kernels on the spare cores too
    /// (see `gpu::warm`): set by `from_env` unless `HEIGHTFORMER_WARM=off`,
    /// off in `Default`.
    pub warm_ahead: bool,
}

/// How CPU tuning runs 3×3 convolutions at stride 1: directly, or as
/// Winograd F(4×4, 3×3) (transforms around batched matrix products, four
/// times fewer multiplies; see `ops::winograd`).
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Winograd {
    Off,
    F4,
}

impl std::str::FromStr for Winograd {
    type Err = String;
    fn from_str(s: &str) -> std::result::Result<Self, String> {
        match s.to_ascii_lowercase().as_str() {
            "off" | "0" | "none" => Ok(Winograd::Off),
            "4" | "f4" | "on" => Ok(Winograd::F4),
            _ => Err(format!("winograd must be `4` or `off`, not `{s}`")),
        }
    }
}

/// Which variants of the kernels suit the adapter. CPU drivers run a
/// workgroup as SIMD lanes on one core: they want one SIMD group per
/// workgroup, large register tiles, and weights read through uniform-buffer
/// windows. GPUs want wide workgroups and few, large dispatches.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Tuning {
    Cpu,
    Gpu,
}

impl std::str::FromStr for Tuning {
    type Err = String;
    fn from_str(s: &str) -> std::result::Result<Self, String> {
        match s.to_ascii_lowercase().as_str() {
            "cpu" => Ok(Tuning::Cpu),
            "gpu" => Ok(Tuning::Gpu),
            _ => Err(format!("tuning must be `cpu` or `gpu`, not `{s}`")),
        }
    }
}

impl GpuOptions {
    pub fn from_env() -> Self {
        let flag = |k: &str| std::env::var(k).map(|v| !v.is_empty() && v != "0").unwrap_or(false);
        GpuOptions {
            adapter_filter: std::env::var("HEIGHTFORMER_ADAPTER").ok().filter(|s| !s.is_empty()),
            cpu_only: flag("HEIGHTFORMER_CPU"),
            disable_float_atomics: flag("HEIGHTFORMER_NO_FLOAT_ATOMICS"),
            checked_shaders: flag("HEIGHTFORMER_CHECKED_SHADERS"),
            // An unknown value falls back to the adapter's kind (reported by `describe`).
            tuning: std::env::var("HEIGHTFORMER_TUNING").ok().and_then(|v| v.parse().ok()),
            winograd: std::env::var("HEIGHTFORMER_WINOGRAD").ok().and_then(|v| v.parse().ok()),
            warm_ahead: !matches!(std::env::var("HEIGHTFORMER_WARM").as_deref(), Ok("off" | "0")),
        }
    }
}

/// Counters that let tests prove a repeated pass allocates nothing new.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub struct GpuStats {
    pub buffers_created: u64,
    pub bytes_allocated: u64,
    pub pipelines_created: u64,
    pub submits: u64,
    /// Bytes copied into scratch texels for texel bindings, over all passes
    /// (constants with texels of their own are bound without a copy).
    pub texel_bytes_copied: u64,
}

#[derive(Default)]
pub(crate) struct Counters {
    pub buffers_created: AtomicU64,
    pub bytes_allocated: AtomicU64,
    pub pipelines_created: AtomicU64,
    pub submits: AtomicU64,
    pub texel_bytes_copied: AtomicU64,
}

/// The device, queue and what we learned about the adapter.
pub struct Gpu {
    pub device: wgpu::Device,
    pub queue: wgpu::Queue,
    info: wgpu::AdapterInfo,
    limits: wgpu::Limits,
    features: wgpu::Features,
    float_atomics: bool,
    tuning: Tuning,
    winograd: Winograd,
    pub(crate) checked_shaders: bool,
    pub(crate) pipelines: PipelineCache,
    pub(crate) pool: BufferPool,
    pub(crate) counters: Arc<Counters>,
    pub(crate) arena: super::recorder::ArenaSlot,
    pub(crate) texels: super::recorder::TexelSlot,
    errors: Arc<Mutex<Vec<String>>>,
    adapter: wgpu::Adapter,
    /// Whether first uses compile on the spare cores too (see `warm`).
    pub(crate) warm_ahead: bool,
}

fn instance() -> wgpu::Instance {
    let mut desc = wgpu::InstanceDescriptor::new_without_display_handle_from_env();
    // The GL backend has no storage-buffer atomics on many drivers and is never
    // the better choice for compute when Vulkan, Metal or DX12 is present.
    if std::env::var_os("WGPU_BACKEND").is_none() {
        desc.backends = wgpu::Backends::PRIMARY;
    }
    wgpu::Instance::new(desc)
}

fn rank(t: wgpu::DeviceType) -> u32 {
    match t {
        wgpu::DeviceType::DiscreteGpu => 0,
        wgpu::DeviceType::IntegratedGpu => 1,
        wgpu::DeviceType::VirtualGpu => 2,
        wgpu::DeviceType::Cpu => 3,
        wgpu::DeviceType::Other => 4,
    }
}

fn describe_info(i: &wgpu::AdapterInfo) -> String {
    format!("{} ({:?}, {:?}, driver {} {})", i.name, i.device_type, i.backend, i.driver, i.driver_info)
}

/// One line per adapter this machine offers, best first.
pub fn list_adapters() -> Vec<String> {
    let inst = instance();
    let mut adapters = pollster::block_on(inst.enumerate_adapters(wgpu::Backends::all()));
    adapters.sort_by_key(|a| rank(a.get_info().device_type));
    adapters.iter().map(|a| describe_info(&a.get_info())).collect()
}

impl Gpu {
    /// Picks an adapter: a real GPU when there is one, lavapipe otherwise, or the
    /// first whose name contains the filter.
    pub fn new(opts: &GpuOptions) -> Result<Gpu> {
        let inst = instance();
        let all = pollster::block_on(inst.enumerate_adapters(wgpu::Backends::all()));
        let names: Vec<String> = all.iter().map(|a| describe_info(&a.get_info())).collect();
        let mut candidates: Vec<wgpu::Adapter> = all
            .into_iter()
            .filter(|a| {
                let info = a.get_info();
                let name_ok = opts.adapter_filter.as_ref().map(|f| info.name.to_lowercase().contains(&f.to_lowercase())).unwrap_or(true);
                let cpu_ok = !opts.cpu_only || info.device_type == wgpu::DeviceType::Cpu;
                name_ok && cpu_ok && info.backend != wgpu::Backend::Noop
            })
            .collect();
        candidates.sort_by_key(|a| {
            let i = a.get_info();
            (rank(i.device_type), (i.backend == wgpu::Backend::Gl) as u32)
        });
        let adapter = candidates.into_iter().next().ok_or_else(|| {
            let wanted = match (&opts.adapter_filter, opts.cpu_only) {
                (Some(f), _) => format!(" whose name contains `{f}`"),
                (None, true) => " of CPU type (is lavapipe installed? apt-get install mesa-vulkan-drivers)".into(),
                (None, false) => " (install a Vulkan driver; on CPU: apt-get install mesa-vulkan-drivers libvulkan1)".into(),
            };
            let have = if names.is_empty() { "none".to_string() } else { names.join("; ") };
            GpuError::NoAdapter(format!("{wanted}; adapters present: {have}"))
        })?;

        let info = adapter.get_info();
        let offered = adapter.features();
        let wanted = wgpu::Features::SHADER_FLOAT32_ATOMIC
            | wgpu::Features::TIMESTAMP_QUERY
            | wgpu::Features::TIMESTAMP_QUERY_INSIDE_ENCODERS
            | wgpu::Features::TIMESTAMP_QUERY_INSIDE_PASSES
            | wgpu::Features::SUBGROUP;
        let mut features = offered & wanted;
        if opts.disable_float_atomics {
            features.remove(wgpu::Features::SHADER_FLOAT32_ATOMIC);
        }
        // wgpu's default limits cap buffers at 256 MiB and workgroup memory at
        // 16 KiB, below what real adapters offer: ask for everything the adapter has.
        let limits = adapter.limits();
        let (device, queue) = pollster::block_on(adapter.request_device(&wgpu::DeviceDescriptor {
            label: Some("heightformer"),
            required_features: features,
            required_limits: limits.clone(),
            experimental_features: wgpu::ExperimentalFeatures::disabled(),
            memory_hints: wgpu::MemoryHints::Performance,
            trace: wgpu::Trace::Off,
        }))
        .map_err(|source| GpuError::Device { adapter: info.name.clone(), source })?;

        let errors: Arc<Mutex<Vec<String>>> = Arc::default();
        let sink = errors.clone();
        device.on_uncaptured_error(Arc::new(move |e: wgpu::Error| {
            sink.lock().unwrap().push(e.to_string());
        }));

        let counters = Arc::new(Counters::default());
        let kind = if info.device_type == wgpu::DeviceType::Cpu { Tuning::Cpu } else { Tuning::Gpu };
        Ok(Gpu {
            // GPU drivers compile at pipeline creation, not in the queue.
            warm_ahead: info.device_type == wgpu::DeviceType::Cpu && opts.warm_ahead,
            adapter,
            float_atomics: features.contains(wgpu::Features::SHADER_FLOAT32_ATOMIC),
            tuning: opts.tuning.unwrap_or(kind),
            winograd: opts.winograd.unwrap_or(Winograd::F4),
            checked_shaders: opts.checked_shaders,
            pipelines: PipelineCache::default(),
            pool: BufferPool::new(counters.clone()),
            counters,
            arena: Default::default(),
            texels: Default::default(),
            errors,
            device,
            queue,
            info,
            limits,
            features,
        })
    }

    /// The adapter from the environment (see [`GpuOptions::from_env`]).
    pub fn from_env() -> Result<Gpu> {
        Gpu::new(&GpuOptions::from_env())
    }

    pub fn info(&self) -> &wgpu::AdapterInfo {
        &self.info
    }
    pub fn limits(&self) -> &wgpu::Limits {
        &self.limits
    }
    pub fn features(&self) -> wgpu::Features {
        self.features
    }
    /// Whether scatter kernels use native `atomic<f32>` adds.
    pub fn has_float_atomics(&self) -> bool {
        self.float_atomics
    }
    pub fn is_cpu(&self) -> bool {
        self.info.device_type == wgpu::DeviceType::Cpu
    }
    /// The kernel variants in use (see [`Tuning`]).
    pub fn tuning(&self) -> Tuning {
        self.tuning
    }
    /// Whether CPU tuning runs 3×3 layers at stride 1 as Winograd (see [`Winograd`]).
    pub fn winograd(&self) -> Winograd {
        self.winograd
    }
    /// What a compile-ahead helper opens: this device's adapter, features
    /// and limits.
    pub(crate) fn warm_device(&self) -> WarmDevice {
        WarmDevice {
            adapter: self.adapter.clone(),
            features: self.features,
            limits: self.limits.clone(),
            checked_shaders: self.checked_shaders,
        }
    }

    pub fn max_binding(&self) -> u64 {
        self.limits.max_storage_buffer_binding_size
    }

    /// One line: adapter, type, backend, driver, and the features we use.
    pub fn describe(&self) -> String {
        format!(
            "{}; kernels: {} tuning{}; float atomics: {}; timestamps: {}; max storage binding {} MiB; max buffer {} MiB",
            describe_info(&self.info),
            match self.tuning {
                Tuning::Cpu => "CPU",
                Tuning::Gpu => "GPU",
            },
            match (self.tuning, self.winograd) {
                (Tuning::Gpu, _) => "",
                (_, Winograd::Off) => ", 3×3 direct",
                (_, Winograd::F4) => ", 3×3 Winograd F(4×4)",
            },
            if self.float_atomics { "native" } else { "compare-exchange fallback" },
            self.features.contains(wgpu::Features::TIMESTAMP_QUERY_INSIDE_PASSES),
            self.limits.max_storage_buffer_binding_size >> 20,
            self.limits.max_buffer_size >> 20,
        )
    }

    pub fn stats(&self) -> GpuStats {
        let c = &self.counters;
        GpuStats {
            buffers_created: c.buffers_created.load(Ordering::Relaxed),
            bytes_allocated: c.bytes_allocated.load(Ordering::Relaxed),
            pipelines_created: c.pipelines_created.load(Ordering::Relaxed),
            submits: c.submits.load(Ordering::Relaxed),
            texel_bytes_copied: c.texel_bytes_copied.load(Ordering::Relaxed),
        }
    }

    /// Errors wgpu reported asynchronously since the last call. Host-side checks
    /// should make this empty; it is the net under them.
    pub(crate) fn take_errors(&self) -> Result<()> {
        let mut e = self.errors.lock().unwrap();
        if e.is_empty() {
            Ok(())
        } else {
            let msg = e.join("; ");
            e.clear();
            Err(GpuError::Validation(msg))
        }
    }

    pub(crate) fn wait(&self) -> Result<()> {
        self.device.poll(wgpu::PollType::wait_indefinitely()).map_err(|e| GpuError::Readback(e.to_string()))?;
        Ok(())
    }

    pub(crate) fn check_buffer_size(&self, what: &str, bytes: u64) -> Result<()> {
        if bytes > self.limits.max_buffer_size {
            return Err(GpuError::BufferTooLarge { what: what.to_string(), bytes, limit: self.limits.max_buffer_size });
        }
        Ok(())
    }
}
