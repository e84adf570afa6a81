//! The GPU core: adapter choice, tensors, buffer reuse, the pipeline cache and the
//! recorder that turns a whole pass into one encoder and one submit.

mod device;
mod params;
mod pipeline;
mod pool;
mod recorder;
mod tensor;
mod warm;

pub use device::{list_adapters, Gpu, GpuOptions, GpuStats, Tuning, Winograd};
pub(crate) use params::gpu_params;
pub use params::{wgsl_struct, ParamField, ParamLayout};
pub use pipeline::{KernelKey, ShaderSource, WG_1D, WG_ROW};
pub use recorder::{Binding, Captured, Recorder, TEXEL_ROW};
pub use tensor::{DType, Tensor};

/// Everything that can go wrong below the model: bad arguments are caught on the
/// host before wgpu sees them, so a caller gets a sentence instead of a
/// validation abort.
#[derive(Debug, thiserror::Error)]
pub enum GpuError {
    #[error("no GPU adapter found{0}")]
    NoAdapter(String),
    #[error("device request failed on {adapter}: {source}")]
    Device {
        adapter: String,
        #[source]
        source: wgpu::RequestDeviceError,
    },
    #[error("{op}: shape mismatch: {detail}")]
    Shape { op: &'static str, detail: String },
    #[error("{op}: invalid argument: {detail}")]
    Invalid { op: &'static str, detail: String },
    #[error("{op}: a binding of {bytes} bytes exceeds this adapter's max_storage_buffer_binding_size of {limit} bytes")]
    BindingTooLarge { op: &'static str, bytes: u64, limit: u64 },
    #[error("{what}: buffer of {bytes} bytes exceeds this adapter's max_buffer_size of {limit} bytes")]
    BufferTooLarge { what: String, bytes: u64, limit: u64 },
    #[error("{op} needs the adapter feature {feature}, which {adapter} does not offer")]
    MissingFeature { op: &'static str, feature: &'static str, adapter: String },
    #[error("shader `{name}` failed to compile: {message}")]
    Shader { name: String, message: String },
    #[error("GPU validation error: {0}")]
    Validation(String),
    #[error("readback failed: {0}")]
    Readback(String),
}

pub type Result<T> = std::result::Result<T, GpuError>;
