//! The recorder: ops append dispatches to it, and `submit` encodes them all into
//! one command encoder and one queue submit.
//!
//! Uniform parameters go into a persistent arena (one `write_buffer` per submit),
//! so recording a pass creates no buffers once the arena has grown to fit it.
//! In capture mode every tensor passed to [`Recorder::stage`] is copied out under
//! its stage name; outside it, `stage` costs nothing.

use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::{Arc, Mutex};

use super::pipeline::ShaderSource;
use super::pool::{self, Allocation, Kind, Pass, Reuse};
use super::warm::{self, WarmSpec};
use super::{DType, Gpu, GpuError, KernelKey, Result, Tensor};

const UNIFORM_ALIGN: u64 = 256;
const CHUNK: u64 = 256 * 1024;
const MAX_TIMESTAMPS: u32 = 512;

/// A storage binding: a whole tensor, or a byte range of it (for tensors larger
/// than one binding, which ops split into several dispatches).
#[derive(Clone, Copy)]
pub enum Binding<'a> {
    Whole(&'a Tensor),
    Range {
        tensor: &'a Tensor,
        offset: u64,
        size: u64,
    },
    /// A byte range read through a `var<uniform>` binding.
    Uniform {
        tensor: &'a Tensor,
        offset: u64,
        size: u64,
    },
    /// A byte range read through a read-only storage texture
    /// (`texture_storage_2d<rgba32float, read>`), [`TEXEL_ROW`] texels to a
    /// row: the recorder copies it into a scratch texture before the
    /// dispatch. CPU drivers load a texel for all lanes of a SIMD group
    /// without a branch, where a storage-buffer load at a per-lane address
    /// takes one bounds-checked branch per lane and component (see
    /// `matmul_bcast.wgsl`).
    Texels {
        tensor: &'a Tensor,
        offset: u64,
        size: u64,
    },
}

/// Texels to a row of a [`Binding::Texels`] texture: texel `i` of the range is
/// at `(i % TEXEL_ROW, i / TEXEL_ROW)` (a power of two, so shaders mask and
/// shift; 64 KiB rows meet every copy alignment).
pub const TEXEL_ROW: u32 = 4096;
const TEXEL_BYTES: u64 = 16;

impl<'a> Binding<'a> {
    fn parts(&self) -> (&'a Tensor, u64, u64) {
        match *self {
            // The whole (rounded) buffer, so vec4 views see every element.
            Binding::Whole(t) => (t, 0, t.alloc.buffer.size()),
            Binding::Range { tensor, offset, size }
            | Binding::Uniform { tensor, offset, size }
            | Binding::Texels { tensor, offset, size } => (tensor, offset, size),
        }
    }

    /// The same bytes, read as texels.
    pub fn texels(self) -> Binding<'a> {
        let (tensor, offset, size) = self.parts();
        Binding::Texels { tensor, offset, size }
    }
}

/// Rows of [`TEXEL_ROW`] texels that `bytes` fill.
fn texel_rows(bytes: u64) -> u32 {
    bytes.div_ceil(TEXEL_BYTES).div_ceil(TEXEL_ROW as u64) as u32
}

/// The scratch textures [`Binding::Texels`] ranges are copied into, one per
/// texel binding of a dispatch (by its position among them). Each grows to
/// the largest range it has taken; a pass with the shapes of an earlier one
/// creates none.
#[derive(Default)]
pub(crate) struct TexelScratch {
    slots: Vec<(wgpu::Texture, wgpu::TextureView, u32)>,
}

impl TexelScratch {
    fn get(&mut self, gpu: &Gpu, slot: usize, rows: u32) -> (wgpu::Texture, wgpu::TextureView) {
        if self.slots.get(slot).is_none_or(|s| s.2 < rows) {
            // At least double, so a first pass that grows a slot creates few;
            // the memory counter holds the slot's current texture only (the
            // one it replaces is freed once the passes using it are done).
            let old = self.slots.get(slot).map_or(0, |s| s.2);
            let rows = rows.div_ceil(64).saturating_mul(64).max(2 * old).min(gpu.limits().max_texture_dimension_2d);
            gpu.counters.bytes_allocated.fetch_sub(old as u64 * TEXEL_ROW as u64 * TEXEL_BYTES, Ordering::Relaxed);
            let (texture, view) = texel_texture(gpu, "texel scratch", rows, wgpu::TextureUsages::empty());
            if slot < self.slots.len() {
                self.slots[slot] = (texture, view, rows);
            } else {
                self.slots.push((texture, view, rows));
            }
        }
        let s = &self.slots[slot];
        (s.0.clone(), s.1.clone())
    }
}

pub(crate) type TexelSlot = Mutex<TexelScratch>;

/// A texture of `rows` rows of [`TEXEL_ROW`] rgba32float texels that kernels
/// bind as storage and copies fill (and `extra`), counted as allocated.
fn texel_texture(gpu: &Gpu, label: &str, rows: u32, extra: wgpu::TextureUsages) -> (wgpu::Texture, wgpu::TextureView) {
    gpu.counters.buffers_created.fetch_add(1, Ordering::Relaxed);
    gpu.counters.bytes_allocated.fetch_add(rows as u64 * TEXEL_ROW as u64 * TEXEL_BYTES, Ordering::Relaxed);
    let texture = gpu.device.create_texture(&wgpu::TextureDescriptor {
        label: Some(label),
        size: wgpu::Extent3d { width: TEXEL_ROW, height: rows, depth_or_array_layers: 1 },
        mip_level_count: 1,
        sample_count: 1,
        dimension: wgpu::TextureDimension::D2,
        format: wgpu::TextureFormat::Rgba32Float,
        usage: wgpu::TextureUsages::STORAGE_BINDING | wgpu::TextureUsages::COPY_DST | extra,
        view_formats: &[],
    });
    let view = texture.create_view(&wgpu::TextureViewDescriptor::default());
    (texture, view)
}

/// A constant tensor's bytes as texels from (0, 0), laid out as a
/// [`Binding::Texels`] range starting at the tensor's first byte: a texel
/// binding of the whole tensor from its start reads this texture instead of
/// a scratch copy made in every pass (the weights of the CPU drivers'
/// kernels, otherwise copied again each frame).
pub(crate) struct TexelMirror {
    texture: wgpu::Texture,
    view: wgpu::TextureView,
    /// Bytes it holds: the tensor's, rounded up to whole texels.
    bytes: u64,
    /// The tensor lives here alone: its buffer is a placeholder of a few
    /// bytes (`Gpu::upload_texels`), so only texel bindings reach its data.
    only: bool,
}

impl TexelMirror {
    /// A mirror of `bytes`, or `None` where they need more rows than a
    /// texture has (those ranges keep their per-pass copies).
    fn new(gpu: &Gpu, bytes: &[u8], only: bool) -> Option<TexelMirror> {
        let len = bytes.len() as u64;
        let rows = texel_rows(len);
        if len == 0 || rows > gpu.limits().max_texture_dimension_2d {
            return None;
        }
        // Read back through a copy when the tensor lives here alone.
        let (texture, view) = texel_texture(gpu, "constant texels", rows, wgpu::TextureUsages::COPY_SRC);
        let mirror = TexelMirror { texture, view, bytes: len.div_ceil(TEXEL_BYTES) * TEXEL_BYTES, only };
        mirror.write(gpu, bytes);
        Some(mirror)
    }

    /// Overwrites the mirror with `bytes` (the tensor's, queued like
    /// `Gpu::write`), run by run of [`texel_runs`]; the last texel is
    /// zero-padded.
    fn write(&self, gpu: &Gpu, bytes: &[u8]) {
        let row_bytes = TEXEL_ROW as usize * TEXEL_BYTES as usize;
        for (y, width, height) in texel_runs(bytes.len() as u64) {
            let start = y as usize * row_bytes;
            let run = &bytes[start..(start + width as usize * height as usize * TEXEL_BYTES as usize).min(bytes.len())];
            let mut padded = Vec::new();
            let data = if run.len().is_multiple_of(TEXEL_BYTES as usize) {
                run
            } else {
                padded.extend_from_slice(run);
                padded.resize(run.len().next_multiple_of(TEXEL_BYTES as usize), 0);
                &padded
            };
            gpu.queue.write_texture(
                texel_row(&self.texture, y),
                data,
                wgpu::TexelCopyBufferLayout { offset: 0, bytes_per_row: Some(width * TEXEL_BYTES as u32), rows_per_image: None },
                wgpu::Extent3d { width, height, depth_or_array_layers: 1 },
            );
        }
    }

    /// Whether a texel binding of `offset..offset + size` reads the mirror.
    fn serves(&self, offset: u64, size: u64) -> bool {
        offset == 0 && size <= self.bytes
    }
}

impl<'a> From<&'a Tensor> for Binding<'a> {
    fn from(t: &'a Tensor) -> Self {
        Binding::Whole(t)
    }
}

/// Uniform memory kept by the device between passes.
#[derive(Default)]
pub(crate) struct UniformArena {
    chunks: Vec<wgpu::Buffer>,
    timestamps: Option<(wgpu::QuerySet, wgpu::Buffer, wgpu::Buffer)>,
}

enum Cmd {
    Dispatch {
        pipeline: wgpu::ComputePipeline,
        bind: wgpu::BindGroup,
        groups: [u32; 3],
    },
    Copy {
        src: wgpu::Buffer,
        src_off: u64,
        dst: wgpu::Buffer,
        dst_off: u64,
        size: u64,
    },
    Clear {
        buf: wgpu::Buffer,
        off: u64,
        size: u64,
    },
    /// `bytes` from `src` at `off` into `texture`'s texels from (0, 0).
    Texels {
        src: wgpu::Buffer,
        off: u64,
        bytes: u64,
        texture: wgpu::Texture,
    },
    /// The texels holding a texels-only constant's `bytes`, into `dst` from 0.
    TexelsOut {
        texture: wgpu::Texture,
        bytes: u64,
        dst: wgpu::Buffer,
    },
    Timestamp(u32),
}

struct Pending {
    name: String,
    shape: Vec<usize>,
    dtype: DType,
    bytes: u64,
    staging: Arc<Allocation>,
}

/// Host copies of tensors read back by one submit, in recording order.
#[derive(Default, Debug)]
pub struct Captured {
    pub tensors: Vec<(String, Vec<usize>, Vec<f32>)>,
    /// GPU time between consecutive marks, in milliseconds, where the adapter
    /// has timestamp queries.
    pub timings: Vec<(String, f64)>,
}

impl Captured {
    pub fn get(&self, name: &str) -> Option<(&[usize], &[f32])> {
        self.tensors.iter().find(|(n, _, _)| n == name).map(|(_, s, d)| (s.as_slice(), d.as_slice()))
    }
}

pub struct Recorder<'g> {
    gpu: &'g Gpu,
    arena: UniformArena,
    /// CPU copy of the uniform data, one Vec per arena chunk.
    uniform_data: Vec<Vec<u8>>,
    cmds: Vec<Cmd>,
    pending: Vec<Pending>,
    marks: Vec<String>,
    capture: bool,
    profile: Profile,
    /// Kernels this pass dispatches that no submit has, in first-use order.
    new_kernels: Vec<WarmSpec>,
    /// Marks the buffers this pass uses, so that a tensor dropped before the
    /// pass has run keeps its buffer from other threads' tensors (see `pool`).
    pass: Pass,
    /// Bytes this pass copies into scratch texels.
    texel_bytes: u64,
}

/// Finer timing marks than the model's stages, from `HEIGHTFORMER_PROFILE_LAYERS`:
/// `1` marks every layer, `kernels` every dispatch under its kernel variant
/// (on CPU drivers a variant's first dispatch includes its compilation).
#[derive(Clone, Copy, PartialEq, Eq)]
enum Profile {
    Stages,
    Layers,
    Kernels,
}

impl Profile {
    fn from_env() -> Profile {
        match std::env::var("HEIGHTFORMER_PROFILE_LAYERS").as_deref() {
            Ok("kernels") => Profile::Kernels,
            Ok("0") | Ok("") | Err(_) => Profile::Stages,
            Ok(_) => Profile::Layers,
        }
    }
}

impl Gpu {
    /// A recorder for one pass. The uniform arena is borrowed from the device and
    /// handed back when the recorder drops, so the next pass reuses it.
    pub fn recorder(&self) -> Recorder<'_> {
        let arena = self.arena.lock().unwrap().take().unwrap_or_default();
        Recorder {
            gpu: self,
            arena,
            uniform_data: Vec::new(),
            cmds: Vec::new(),
            pending: Vec::new(),
            marks: Vec::new(),
            capture: false,
            profile: Profile::from_env(),
            new_kernels: Vec::new(),
            pass: pool::begin(),
            texel_bytes: 0,
        }
    }

    /// An uninitialised tensor from the pool, for the device to write.
    pub fn empty(&self, shape: &[usize], dtype: DType) -> Result<Tensor> {
        self.take(shape, dtype, Reuse::InPass)
    }

    fn take(&self, shape: &[usize], dtype: DType, reuse: Reuse) -> Result<Tensor> {
        let n: usize = shape.iter().product();
        let bytes = (n * dtype.size()) as u64;
        self.check_buffer_size(&format!("tensor {shape:?}"), bytes)?;
        Ok(Tensor::new(self.pool.take(&self.device, Kind::Storage, bytes, reuse), shape.to_vec(), dtype))
    }

    pub fn upload(&self, shape: &[usize], data: &[f32]) -> Result<Tensor> {
        self.upload_typed(shape, bytemuck::cast_slice(data), data.len(), DType::F32)
    }

    pub fn upload_u32(&self, shape: &[usize], data: &[u32]) -> Result<Tensor> {
        self.upload_typed(shape, bytemuck::cast_slice(data), data.len(), DType::U32)
    }

    pub fn upload_i32(&self, shape: &[usize], data: &[i32]) -> Result<Tensor> {
        self.upload_typed(shape, bytemuck::cast_slice(data), data.len(), DType::I32)
    }

    fn upload_typed(&self, shape: &[usize], bytes: &[u8], len: usize, dtype: DType) -> Result<Tensor> {
        let n: usize = shape.iter().product();
        if n != len {
            return Err(GpuError::Shape { op: "upload", detail: format!("shape {shape:?} holds {n} elements, data has {len}") });
        }
        // Not a buffer a pass still to run holds: the write lands before it runs.
        let t = self.take(shape, dtype, Reuse::Released)?;
        self.write(&t, bytes)?;
        Ok(t)
    }

    /// As [`Gpu::upload`], for data that passes read but never write (a
    /// layer's weights): on CPU drivers it is also kept as texels, which the
    /// kernels that read it as texels bind directly instead of copying it
    /// into scratch texels in every pass.
    pub fn upload_constant(&self, shape: &[usize], data: &[f32]) -> Result<Tensor> {
        let mut t = self.upload(shape, data)?;
        if self.tuning() == super::Tuning::Cpu {
            t.texels = TexelMirror::new(self, bytemuck::cast_slice(data), false).map(Arc::new);
        }
        Ok(t)
    }

    /// As [`Gpu::upload_constant`], for data that kernels only ever read as
    /// texels (the broadcast kernels' packed weights): on CPU drivers it is
    /// kept as texels alone, without a buffer of the same bytes. Reading it
    /// back copies the texels out; binding it as a buffer is an error.
    pub fn upload_texels(&self, shape: &[usize], data: &[f32]) -> Result<Tensor> {
        let n: usize = shape.iter().product();
        if n != data.len() {
            return Err(GpuError::Shape { op: "upload", detail: format!("shape {shape:?} holds {n} elements, data has {}", data.len()) });
        }
        if self.tuning() == super::Tuning::Cpu {
            if let Some(m) = TexelMirror::new(self, bytemuck::cast_slice(data), true) {
                // A buffer for stand-in bindings (a bias the kernel skips).
                let placeholder = self.pool.take(&self.device, Kind::Storage, TEXEL_BYTES, Reuse::Released);
                let mut t = Tensor::new(placeholder, shape.to_vec(), DType::F32);
                t.texels = Some(Arc::new(m));
                return Ok(t);
            }
        }
        self.upload_constant(shape, data)
    }

    /// Overwrites a tensor's contents (queued before the next submit).
    pub fn write(&self, t: &Tensor, bytes: &[u8]) -> Result<()> {
        if bytes.len() as u64 != t.bytes() {
            return Err(GpuError::Shape {
                op: "write",
                detail: format!("tensor {:?} takes {} bytes, got {}", t.shape(), t.bytes(), bytes.len()),
            });
        }
        if !bytes.is_empty() {
            if !t.texels.as_ref().is_some_and(|m| m.only) {
                self.queue.write_buffer(t.buffer(), 0, bytes);
            }
            if let Some(m) = &t.texels {
                m.write(self, bytes);
            }
        }
        Ok(())
    }

    /// Reads a tensor back as f32 (u32/i32 tensors are converted).
    pub fn read(&self, t: &Tensor) -> Result<Vec<f32>> {
        let mut rec = self.recorder();
        rec.read_back("read", t);
        let mut c = rec.submit()?;
        Ok(c.tensors.pop().map(|x| x.2).unwrap_or_default())
    }
}

impl Drop for Recorder<'_> {
    fn drop(&mut self) {
        pool::finish(&self.pass);
        let arena = std::mem::take(&mut self.arena);
        *self.gpu.arena.lock().unwrap() = Some(arena);
    }
}

/// The runs of texels from (0, 0) that hold `bytes`, as (first row, texels
/// per row, rows): the whole rows, then what is left of the last.
fn texel_runs(bytes: u64) -> impl Iterator<Item = (u32, u32, u32)> {
    let texels = bytes.div_ceil(TEXEL_BYTES);
    let (rows, rest) = ((texels / TEXEL_ROW as u64) as u32, (texels % TEXEL_ROW as u64) as u32);
    [(0, TEXEL_ROW, rows), (rows, rest, 1)].into_iter().filter(|&(_, width, height)| width > 0 && height > 0)
}

/// Row `y` of a texel texture, from its first texel.
fn texel_row(texture: &wgpu::Texture, y: u32) -> wgpu::TexelCopyTextureInfo<'_> {
    wgpu::TexelCopyTextureInfo { texture, mip_level: 0, origin: wgpu::Origin3d { x: 0, y, z: 0 }, aspect: wgpu::TextureAspect::All }
}

/// A buffer's bytes from `offset` laid out as texel rows.
fn buffer_rows(buffer: &wgpu::Buffer, offset: u64) -> wgpu::TexelCopyBufferInfo<'_> {
    let bytes_per_row = Some(TEXEL_ROW * TEXEL_BYTES as u32);
    wgpu::TexelCopyBufferInfo { buffer, layout: wgpu::TexelCopyBufferLayout { offset, bytes_per_row, rows_per_image: None } }
}

/// Encodes the copy of `bytes` at `off` into texels from (0, 0).
fn copy_texels(enc: &mut wgpu::CommandEncoder, src: &wgpu::Buffer, off: u64, bytes: u64, texture: &wgpu::Texture) {
    let row_bytes = TEXEL_ROW as u64 * TEXEL_BYTES;
    for (y, width, height) in texel_runs(bytes) {
        let size = wgpu::Extent3d { width, height, depth_or_array_layers: 1 };
        enc.copy_buffer_to_texture(buffer_rows(src, off + y as u64 * row_bytes), texel_row(texture, y), size);
    }
}

/// The copy back of [`copy_texels`]: texels from (0, 0) holding `bytes`,
/// into `dst` from 0 (whole texels).
fn copy_texels_out(enc: &mut wgpu::CommandEncoder, texture: &wgpu::Texture, bytes: u64, dst: &wgpu::Buffer) {
    let row_bytes = TEXEL_ROW as u64 * TEXEL_BYTES;
    for (y, width, height) in texel_runs(bytes) {
        let size = wgpu::Extent3d { width, height, depth_or_array_layers: 1 };
        enc.copy_texture_to_buffer(texel_row(texture, y), buffer_rows(dst, y as u64 * row_bytes), size);
    }
}

pub(crate) type ArenaSlot = Mutex<Option<UniformArena>>;

impl<'g> Recorder<'g> {
    pub fn gpu(&self) -> &'g Gpu {
        self.gpu
    }

    /// Turns on capture mode: every [`Recorder::stage`] is copied out.
    pub fn with_capture(mut self, on: bool) -> Self {
        self.capture = on;
        self
    }

    pub fn capturing(&self) -> bool {
        self.capture
    }

    fn uniform_slot(&mut self, bytes: &[u8]) -> (usize, u64) {
        let len = (bytes.len() as u64).div_ceil(UNIFORM_ALIGN) * UNIFORM_ALIGN;
        let fits = self.uniform_data.last().map(|d| d.len() as u64 + len <= CHUNK).unwrap_or(false);
        if !fits {
            self.uniform_data.push(Vec::with_capacity(CHUNK as usize));
        }
        let idx = self.uniform_data.len() - 1;
        if self.arena.chunks.len() <= idx {
            self.gpu.counters.buffers_created.fetch_add(1, Ordering::Relaxed);
            self.gpu.counters.bytes_allocated.fetch_add(CHUNK, Ordering::Relaxed);
            self.arena.chunks.push(self.gpu.device.create_buffer(&wgpu::BufferDescriptor {
                label: Some("uniform arena"),
                size: CHUNK,
                usage: wgpu::BufferUsages::UNIFORM | wgpu::BufferUsages::COPY_DST,
                mapped_at_creation: false,
            }));
        }
        let data = &mut self.uniform_data[idx];
        let off = data.len() as u64;
        data.extend_from_slice(bytes);
        data.resize((off + len) as usize, 0);
        (idx, off)
    }

    /// Appends one dispatch. Binding 0 of the shader is the parameter struct,
    /// bindings 1.. are `storage` in order (storage buffers, or uniform windows
    /// given as [`Binding::Uniform`]).
    pub fn dispatch<P: bytemuck::Pod>(
        &mut self,
        src: &ShaderSource,
        key: &KernelKey,
        params: &P,
        storage: &[Binding<'_>],
        groups: [u32; 3],
    ) -> Result<()> {
        let numbered: Vec<(u32, Binding<'_>)> = storage.iter().enumerate().map(|(i, b)| (i as u32 + 1, *b)).collect();
        self.dispatch_at(src, key, params, &numbered, groups)
    }

    /// Like [`Recorder::dispatch`] with explicit binding numbers, for entry
    /// points that use a subset of a shader's bindings.
    pub fn dispatch_at<P: bytemuck::Pod>(
        &mut self,
        src: &ShaderSource,
        key: &KernelKey,
        params: &P,
        storage: &[(u32, Binding<'_>)],
        groups: [u32; 3],
    ) -> Result<()> {
        let lim = self.gpu.limits();
        let max_groups = lim.max_compute_workgroups_per_dimension;
        if groups.iter().any(|&g| g > max_groups) {
            return Err(GpuError::Invalid {
                op: key.entry,
                detail: format!("{groups:?} workgroups exceed the adapter's {max_groups} per dimension"),
            });
        }
        if groups.contains(&0) {
            return Ok(());
        }
        for (_, b) in storage {
            let (t, off, size) = b.parts();
            let (max_binding, align) = match b {
                Binding::Uniform { .. } => (lim.max_uniform_buffer_binding_size, lim.min_uniform_buffer_offset_alignment as u64),
                Binding::Texels { .. } => (lim.max_texture_dimension_2d as u64 * TEXEL_ROW as u64 * TEXEL_BYTES, TEXEL_BYTES),
                _ => (self.gpu.max_binding(), lim.min_storage_buffer_offset_alignment as u64),
            };
            if size > max_binding {
                return Err(GpuError::BindingTooLarge { op: key.entry, bytes: size, limit: max_binding });
            }
            // Texel copies take whole texels: a range's last one must lie in
            // the buffer (or the constant's own texels, where they serve it).
            let texels = matches!(b, Binding::Texels { .. });
            let end = if texels { (off + size).div_ceil(TEXEL_BYTES) * TEXEL_BYTES } else { off + size };
            let mirrored = texels && t.texels.as_ref().is_some_and(|m| m.serves(off, size));
            if !texels && t.texels.as_ref().is_some_and(|m| m.only) {
                return Err(GpuError::Invalid {
                    op: key.entry,
                    detail: format!("{t:?} lives only as texels: it cannot be bound as a buffer"),
                });
            }
            if size == 0 || off % align != 0 || (!mirrored && end > t.alloc.buffer.size()) {
                return Err(GpuError::Invalid {
                    op: key.entry,
                    detail: format!("binding range {off}+{size} of {t:?} is empty, misaligned or out of range"),
                });
            }
        }
        let pipeline = self.gpu.pipelines.get(self.gpu, src, key)?;
        for (_, b) in storage {
            b.parts().0.alloc.used_by(&self.pass);
        }
        if self.gpu.pipelines.is_new(key) && !self.new_kernels.iter().any(|w| &w.key == key) {
            let sizes = storage.iter().map(|(i, b)| (*i, if matches!(b, Binding::Texels { .. }) { None } else { Some(b.parts().2) }));
            self.new_kernels.push(WarmSpec::new(*src, key.clone(), std::mem::size_of::<P>() as u64, sizes));
        }
        let (chunk, off) = self.uniform_slot(bytemuck::bytes_of(params));
        let mut entries = Vec::with_capacity(storage.len() + 1);
        entries.push(wgpu::BindGroupEntry {
            binding: 0,
            resource: wgpu::BindingResource::Buffer(wgpu::BufferBinding {
                buffer: &self.arena.chunks[chunk],
                offset: off,
                size: std::num::NonZeroU64::new(std::mem::size_of::<P>() as u64),
            }),
        });
        let mut views = Vec::new();
        // Scratch slots by position among the copied bindings.
        let mut slot = 0;
        for (_, b) in storage {
            if let Binding::Texels { tensor, offset, size } = *b {
                if let Some(m) = tensor.texels.as_ref().filter(|m| m.serves(offset, size)) {
                    views.push(m.view.clone());
                    continue;
                }
                let (texture, view) = self.gpu.texels.lock().unwrap().get(self.gpu, slot, texel_rows(size));
                slot += 1;
                self.gpu.counters.texel_bytes_copied.fetch_add(size, Ordering::Relaxed);
                self.texel_bytes += size;
                self.cmds.push(Cmd::Texels { src: tensor.buffer().clone(), off: offset, bytes: size, texture });
                views.push(view);
            }
        }
        let mut views = views.iter();
        for (i, b) in storage {
            let (t, o, s) = b.parts();
            let resource = match b {
                Binding::Texels { .. } => wgpu::BindingResource::TextureView(views.next().expect("one view per texel binding")),
                _ => {
                    wgpu::BindingResource::Buffer(wgpu::BufferBinding { buffer: t.buffer(), offset: o, size: std::num::NonZeroU64::new(s) })
                }
            };
            entries.push(wgpu::BindGroupEntry { binding: *i, resource });
        }
        let layout = pipeline.get_bind_group_layout(0);
        let bind =
            self.gpu.device.create_bind_group(&wgpu::BindGroupDescriptor { label: Some(key.entry), layout: &layout, entries: &entries });
        self.cmds.push(Cmd::Dispatch { pipeline, bind, groups });
        if self.profile == Profile::Kernels {
            self.mark(&key.to_string());
        }
        Ok(())
    }

    /// Copies `size` bytes between tensors.
    pub fn copy(&mut self, src: &Tensor, src_off: u64, dst: &Tensor, dst_off: u64, size: u64) -> Result<()> {
        if src_off + size > src.bytes()
            || dst_off + size > dst.bytes()
            || !size.is_multiple_of(4)
            || !src_off.is_multiple_of(4)
            || !dst_off.is_multiple_of(4)
        {
            return Err(GpuError::Invalid {
                op: "copy",
                detail: format!("{size} bytes from {src:?}+{src_off} to {dst:?}+{dst_off} out of range or unaligned"),
            });
        }
        if size > 0 {
            self.cmds.push(Cmd::Copy { src: src.buffer().clone(), src_off, dst: dst.buffer().clone(), dst_off, size });
            src.alloc.used_by(&self.pass);
            dst.alloc.used_by(&self.pass);
        }
        Ok(())
    }

    /// Fills a tensor with zero bits.
    pub fn zero(&mut self, t: &Tensor) {
        self.cmds.push(Cmd::Clear { buf: t.buffer().clone(), off: 0, size: t.bytes() });
        t.alloc.used_by(&self.pass);
    }

    /// Copies `t` out under `name` when capture mode is on.
    pub fn stage(&mut self, name: &str, t: &Tensor) {
        if self.capture {
            self.read_back(name, t);
        }
    }

    /// Bytes the pass recorded so far copies into scratch texels (operands
    /// read as texels that are not constants with texels of their own).
    pub fn texel_bytes_copied(&self) -> u64 {
        self.texel_bytes
    }

    /// Copies `t` out under `name` unconditionally (results a caller needs).
    pub fn read_back(&mut self, name: &str, t: &Tensor) {
        let bytes = t.bytes();
        let only = t.texels.as_ref().filter(|m| m.only);
        // Texels copy out whole: the staging takes the last one's padding.
        let staging_bytes = if only.is_some() { bytes.div_ceil(TEXEL_BYTES) * TEXEL_BYTES } else { bytes };
        let staging = self.gpu.pool.take(&self.gpu.device, Kind::Staging, staging_bytes, Reuse::Released);
        if bytes > 0 {
            match only {
                Some(m) => self.cmds.push(Cmd::TexelsOut { texture: m.texture.clone(), bytes, dst: staging.buffer.clone() }),
                None => {
                    self.cmds.push(Cmd::Copy { src: t.buffer().clone(), src_off: 0, dst: staging.buffer.clone(), dst_off: 0, size: bytes })
                }
            }
            t.alloc.used_by(&self.pass);
        }
        self.pending.push(Pending { name: name.to_string(), shape: t.shape().to_vec(), dtype: t.dtype(), bytes, staging });
    }

    /// Marks the end of a named stage for GPU timing (no-op without timestamp
    /// queries). The time reported for `name` runs from the previous mark.
    pub fn mark(&mut self, name: &str) {
        let feats = wgpu::Features::TIMESTAMP_QUERY | wgpu::Features::TIMESTAMP_QUERY_INSIDE_ENCODERS;
        if !self.gpu.features().contains(feats) || self.marks.len() as u32 >= MAX_TIMESTAMPS {
            return;
        }
        if self.arena.timestamps.is_none() {
            let qs = self.gpu.device.create_query_set(&wgpu::QuerySetDescriptor {
                label: Some("stage timestamps"),
                ty: wgpu::QueryType::Timestamp,
                count: MAX_TIMESTAMPS,
            });
            let size = MAX_TIMESTAMPS as u64 * 8;
            let resolve = self.gpu.device.create_buffer(&wgpu::BufferDescriptor {
                label: Some("timestamp resolve"),
                size,
                usage: wgpu::BufferUsages::QUERY_RESOLVE | wgpu::BufferUsages::COPY_SRC,
                mapped_at_creation: false,
            });
            let read = self.gpu.device.create_buffer(&wgpu::BufferDescriptor {
                label: Some("timestamp read"),
                size,
                usage: wgpu::BufferUsages::MAP_READ | wgpu::BufferUsages::COPY_DST,
                mapped_at_creation: false,
            });
            self.gpu.counters.buffers_created.fetch_add(2, Ordering::Relaxed);
            self.arena.timestamps = Some((qs, resolve, read));
        }
        if self.marks.is_empty() {
            // The first stage runs from the start of the pass.
            self.cmds.insert(0, Cmd::Timestamp(0));
            self.marks.push(String::new());
        }
        self.cmds.push(Cmd::Timestamp(self.marks.len() as u32));
        self.marks.push(name.to_string());
    }

    /// Like [`Recorder::mark`], for single layers: only when
    /// `HEIGHTFORMER_PROFILE_LAYERS=1`, since every mark splits the pass.
    pub fn mark_layer(&mut self, name: &str) {
        if self.profile == Profile::Layers {
            self.mark(name);
        }
    }

    /// The kernels of this pass that no submit has dispatched yet, in
    /// first-use order.
    #[cfg(test)]
    pub(crate) fn new_kernels(&self) -> &[WarmSpec] {
        &self.new_kernels
    }

    /// Number of dispatches recorded so far.
    pub fn dispatches(&self) -> usize {
        self.cmds.iter().filter(|c| matches!(c, Cmd::Dispatch { .. })).count()
    }

    /// Encodes everything into one encoder, submits once, waits, and returns what
    /// was read back.
    pub fn submit(self) -> Result<Captured> {
        let mut me = self;
        let words = me.encode_and_wait()?;
        let mut out = Captured::default();
        for (p, w) in me.pending.iter().zip(words.iter()) {
            let data = match p.dtype {
                DType::F32 => bytemuck::cast_slice::<u32, f32>(w).to_vec(),
                DType::U32 => w.iter().map(|&x| x as f32).collect(),
                DType::I32 => w.iter().map(|&x| x as i32 as f32).collect(),
            };
            out.tensors.push((p.name.clone(), p.shape.clone(), data));
        }
        out.timings = me.read_timings()?;
        me.pending.clear();
        Ok(out)
    }

    fn encode_and_wait(&mut self) -> Result<Vec<Vec<u32>>> {
        let gpu = self.gpu;
        for (i, data) in self.uniform_data.iter().enumerate() {
            if !data.is_empty() {
                gpu.queue.write_buffer(&self.arena.chunks[i], 0, data);
            }
        }
        let mut enc = gpu.device.create_command_encoder(&wgpu::CommandEncoderDescriptor { label: Some("pass") });
        let mut i = 0;
        let cmds = std::mem::take(&mut self.cmds);
        while i < cmds.len() {
            match &cmds[i] {
                Cmd::Dispatch { .. } => {
                    let mut pass = enc.begin_compute_pass(&wgpu::ComputePassDescriptor { label: None, timestamp_writes: None });
                    while let Some(Cmd::Dispatch { pipeline, bind, groups }) = cmds.get(i) {
                        pass.set_pipeline(pipeline);
                        pass.set_bind_group(0, bind, &[]);
                        pass.dispatch_workgroups(groups[0], groups[1], groups[2]);
                        i += 1;
                    }
                    continue;
                }
                Cmd::Copy { src, src_off, dst, dst_off, size } => enc.copy_buffer_to_buffer(src, *src_off, dst, *dst_off, *size),
                Cmd::Clear { buf, off, size } => enc.clear_buffer(buf, *off, Some(*size)),
                Cmd::Texels { src, off, bytes, texture } => copy_texels(&mut enc, src, *off, *bytes, texture),
                Cmd::TexelsOut { texture, bytes, dst } => copy_texels_out(&mut enc, texture, *bytes, dst),
                Cmd::Timestamp(q) => {
                    if let Some((qs, _, _)) = &self.arena.timestamps {
                        enc.write_timestamp(qs, *q);
                    }
                }
            }
            i += 1;
        }
        if !self.marks.is_empty() {
            if let Some((qs, resolve, read)) = &self.arena.timestamps {
                let n = self.marks.len() as u32;
                enc.resolve_query_set(qs, 0..n, resolve, 0);
                enc.copy_buffer_to_buffer(resolve, 0, read, 0, n as u64 * 8);
            }
        }
        let new_kernels = Arc::new(std::mem::take(&mut self.new_kernels));
        let stop = Arc::new(AtomicBool::new(false));
        let helpers = if gpu.warm_ahead && new_kernels.len() >= warm::MIN_NEW_KERNELS {
            warm::spawn(&gpu.warm_device(), &new_kernels, &stop)
        } else {
            Vec::new()
        };
        gpu.queue.submit(Some(enc.finish()));
        gpu.counters.submits.fetch_add(1, Ordering::Relaxed);

        for p in &self.pending {
            if p.bytes > 0 {
                p.staging.buffer.slice(0..p.bytes).map_async(wgpu::MapMode::Read, |_| {});
            }
        }
        if !self.marks.is_empty() {
            if let Some((_, _, read)) = &self.arena.timestamps {
                read.slice(0..self.marks.len() as u64 * 8).map_async(wgpu::MapMode::Read, |_| {});
            }
        }
        let waited = gpu.wait();
        pool::finish(&self.pass);
        gpu.pipelines.mark_dispatched(new_kernels.iter().map(|w| &w.key));
        stop.store(true, Ordering::Relaxed);
        // Each finishes the kernel it is on: no compilation outlives the submit.
        for h in helpers {
            let _ = h.join();
        }
        waited?;
        gpu.take_errors()?;
        let mut out = Vec::with_capacity(self.pending.len());
        for p in &self.pending {
            if p.bytes == 0 {
                out.push(Vec::new());
                continue;
            }
            let words = {
                let view =
                    p.staging.buffer.slice(0..p.bytes).get_mapped_range().map_err(|e| GpuError::Readback(format!("{}: {e}", p.name)))?;
                bytemuck::cast_slice::<u8, u32>(&view).to_vec()
            };
            p.staging.buffer.unmap();
            out.push(words);
        }
        Ok(out)
    }

    fn read_timings(&mut self) -> Result<Vec<(String, f64)>> {
        let Some((_, _, read)) = &self.arena.timestamps else { return Ok(Vec::new()) };
        if self.marks.is_empty() {
            return Ok(Vec::new());
        }
        let n = self.marks.len();
        let ticks: Vec<u64> = {
            let view = read.slice(0..n as u64 * 8).get_mapped_range().map_err(|e| GpuError::Readback(format!("timestamps: {e}")))?;
            bytemuck::cast_slice::<u8, u64>(&view).to_vec()
        };
        read.unmap();
        let period = self.gpu.queue.get_timestamp_period() as f64;
        let marks = std::mem::take(&mut self.marks);
        Ok((1..n).map(|i| (marks[i].clone(), ticks[i].saturating_sub(ticks[i - 1]) as f64 * period / 1e6)).collect())
    }
}
