//! Compiling a submit's new kernels on the spare cores (CPU drivers).
//!
//! lavapipe compiles a pipeline at its first dispatch, on the queue's one
//! thread, so a fresh machine's first frame compiles its kernels one after the
//! other while the other cores wait. Another device on the same adapter has a
//! queue thread of its own, and all share Mesa's shader cache: helper threads
//! dispatch the same pipelines there with no workgroups (which compiles them:
//! lavapipe builds the pipeline's code before it looks at the grid), starting
//! from the last first use, so each lands in the cache before the frame
//! reaches it. The frame finds a helper's code there by content, so nothing a
//! helper does can change a result. Helpers stop when the submit they serve
//! has finished (after the kernel each is on), and a kernel a helper's device
//! refuses is only logged: the frame then compiles it itself.

use std::collections::HashMap;
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::Arc;
use std::thread::JoinHandle;

use super::pipeline::{create_module, create_pipeline, KernelKey, ShaderSource};

/// Below this many new kernels in one submit a second device costs more than
/// it saves (its creation and the helper's own compilations).
pub(crate) const MIN_NEW_KERNELS: usize = 4;

/// One kernel as the frame first dispatched it: enough to build the same
/// pipeline and a bind group of the same layout elsewhere.
#[derive(Clone)]
pub(crate) struct WarmSpec {
    pub src: ShaderSource,
    pub key: KernelKey,
    /// (binding number, bytes) of each binding, None for a texture of
    /// texels; the helper binds buffers that are both uniform and storage, so
    /// a buffer's kind need not be known.
    pub bindings: Vec<(u32, Option<u64>)>,
}

/// The largest buffer a helper binds in a tensor's place: it needs only meet
/// the layout's minimum sizes.
const BINDING_BYTES: u64 = 64 * 1024;

impl WarmSpec {
    /// From a dispatch: its parameter struct's size (binding 0) and the
    /// (number, bytes or None for texels) of its other bindings.
    pub fn new(src: ShaderSource, key: KernelKey, params_bytes: u64, storage: impl Iterator<Item = (u32, Option<u64>)>) -> Self {
        let mut bindings = vec![(0, Some(params_bytes))];
        bindings.extend(storage.map(|(i, bytes)| (i, bytes.map(|b| b.min(BINDING_BYTES)))));
        WarmSpec { src, key, bindings }
    }
}

/// The device the helpers need: the same adapter, features and limits, so
/// that the shader code, and with it the cache key, is the same.
#[derive(Clone)]
pub(crate) struct WarmDevice {
    pub adapter: wgpu::Adapter,
    pub features: wgpu::Features,
    pub limits: wgpu::Limits,
    pub checked_shaders: bool,
}

/// Helpers for a machine with `cores` cores: none on one core, else one per
/// spare core up to three (each compiles on one core, and the frame's own
/// dispatches want the rest).
pub(crate) fn helpers(cores: usize) -> usize {
    cores.saturating_sub(1).min(3)
}

/// Which of `n` kernels (in first-use order) helper `h` of `of` compiles, in
/// its order: from the last backwards, every `of`-th, so the helpers start
/// where the frame ends and meet it somewhere in the middle.
pub(crate) fn share(n: usize, h: usize, of: usize) -> impl Iterator<Item = usize> {
    (0..n).rev().skip(h).step_by(of.max(1))
}

/// Starts the helpers on `specs` (in first-use order); each compiles its share
/// until `stop` is set.
pub(crate) fn spawn(dev: &WarmDevice, specs: &Arc<Vec<WarmSpec>>, stop: &Arc<AtomicBool>) -> Vec<JoinHandle<()>> {
    let of = helpers(std::thread::available_parallelism().map_or(1, |n| n.get()));
    (0..of)
        .filter_map(|h| {
            let (dev, specs, stop) = (dev.clone(), specs.clone(), stop.clone());
            std::thread::Builder::new()
                .name(format!("heightformer-warm-{h}"))
                .spawn(move || {
                    let started = std::time::Instant::now();
                    let Some((device, queue)) = dev.open() else { return };
                    let mut modules = HashMap::new();
                    let (mut done, mut failed) = (0, 0);
                    for i in share(specs.len(), h, of) {
                        if stop.load(Ordering::Relaxed) {
                            break;
                        }
                        let t = std::time::Instant::now();
                        match warm_one(&device, &queue, &mut modules, &specs[i], dev.checked_shaders) {
                            Ok(()) => {
                                done += 1;
                                log::trace!("warm helper {h}: {} in {:.0} ms", specs[i].key, t.elapsed().as_secs_f64() * 1e3);
                            }
                            Err(e) => {
                                failed += 1;
                                log::debug!("warm: {}: {e}", specs[i].key);
                            }
                        }
                    }
                    log::debug!(
                        "warm helper {h}: {done} kernels compiled ahead ({failed} refused) of {} in {:.0} ms",
                        specs.len(),
                        started.elapsed().as_secs_f64() * 1e3
                    );
                })
                .ok()
        })
        .collect()
}

impl WarmDevice {
    fn open(&self) -> Option<(wgpu::Device, wgpu::Queue)> {
        let (device, queue) = pollster::block_on(self.adapter.request_device(&wgpu::DeviceDescriptor {
            label: Some("heightformer-warm"),
            required_features: self.features,
            required_limits: self.limits.clone(),
            experimental_features: wgpu::ExperimentalFeatures::disabled(),
            memory_hints: wgpu::MemoryHints::MemoryUsage,
            trace: wgpu::Trace::Off,
        }))
        .ok()?;
        device.on_uncaptured_error(Arc::new(|_| {}));
        Some((device, queue))
    }
}

/// Builds `spec`'s pipeline on `device` and dispatches it with no workgroups
/// (which compiles it on CPU drivers); the error is the device's, if it
/// refused the pipeline or the bind group.
pub(crate) fn warm_one(
    device: &wgpu::Device,
    queue: &wgpu::Queue,
    modules: &mut HashMap<&'static str, wgpu::ShaderModule>,
    spec: &WarmSpec,
    checked: bool,
) -> Result<(), String> {
    let scope = device.push_error_scope(wgpu::ErrorFilter::Validation);
    let module = modules.entry(spec.src.name).or_insert_with(|| create_module(device, &spec.src, checked));
    let pipeline = create_pipeline(device, module, &spec.key, None);
    let usage = wgpu::BufferUsages::STORAGE | wgpu::BufferUsages::UNIFORM;
    enum Stand {
        Buffer(wgpu::Buffer),
        Texels(wgpu::TextureView),
    }
    let resources: Vec<Stand> = spec
        .bindings
        .iter()
        .map(|&(_, bytes)| match bytes {
            Some(size) => {
                Stand::Buffer(device.create_buffer(&wgpu::BufferDescriptor { label: None, size, usage, mapped_at_creation: false }))
            }
            None => Stand::Texels(texel_texture(device)),
        })
        .collect();
    let entries: Vec<wgpu::BindGroupEntry> = spec
        .bindings
        .iter()
        .zip(&resources)
        .map(|(&(binding, _), r)| wgpu::BindGroupEntry {
            binding,
            resource: match r {
                Stand::Buffer(b) => b.as_entire_binding(),
                Stand::Texels(view) => wgpu::BindingResource::TextureView(view),
            },
        })
        .collect();
    let layout = pipeline.get_bind_group_layout(0);
    let bind = device.create_bind_group(&wgpu::BindGroupDescriptor { label: None, layout: &layout, entries: &entries });
    let mut enc = device.create_command_encoder(&wgpu::CommandEncoderDescriptor { label: None });
    {
        let mut pass = enc.begin_compute_pass(&wgpu::ComputePassDescriptor { label: None, timestamp_writes: None });
        pass.set_pipeline(&pipeline);
        pass.set_bind_group(0, &bind, &[]);
        pass.dispatch_workgroups(0, 0, 0);
    }
    let error = pollster::block_on(scope.pop());
    if let Some(e) = error {
        return Err(e.to_string());
    }
    queue.submit(Some(enc.finish()));
    device.poll(wgpu::PollType::wait_indefinitely()).map(|_| ()).map_err(|e| e.to_string())
}

/// A one-texel stand-in for a texel binding (`recorder::Binding::Texels`).
fn texel_texture(device: &wgpu::Device) -> wgpu::TextureView {
    device
        .create_texture(&wgpu::TextureDescriptor {
            label: None,
            size: wgpu::Extent3d { width: 1, height: 1, depth_or_array_layers: 1 },
            mip_level_count: 1,
            sample_count: 1,
            dimension: wgpu::TextureDimension::D2,
            format: wgpu::TextureFormat::Rgba32Float,
            usage: wgpu::TextureUsages::STORAGE_BINDING,
            view_formats: &[],
        })
        .create_view(&wgpu::TextureViewDescriptor::default())
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::gpu::{DType, Gpu, GpuOptions};
    use crate::ops::conv::{conv2d_ref, Conv2d, ConvWeights};
    use crate::ops::matmul::{matmul_ref, Matmul, PackedRows};
    use crate::ops::softmax::{softmax, softmax_ref};
    use crate::ops::testutil::{assert_close, gpu, rand_vec};
    use crate::ops::Act;

    #[test]
    fn helpers_share_every_kernel_once_from_the_end() {
        assert_eq!([1, 2, 3, 4, 16].map(helpers), [0, 1, 2, 3, 3]);
        for n in 0..12 {
            for of in 1..4 {
                let mut seen: Vec<usize> = (0..of).flat_map(|h| share(n, h, of)).collect();
                seen.sort();
                assert_eq!(seen, (0..n).collect::<Vec<_>>(), "{n} kernels over {of} helpers");
                for h in 0..of.min(n) {
                    assert_eq!(share(n, h, of).next(), Some(n - 1 - h), "helper {h} of {of} starts at the end");
                }
            }
        }
    }

    /// A pass of several kernel families (uniform windows among the bindings):
    /// every new kernel is collected once, a helper's device accepts each, the
    /// pass with its helpers gives the references' values, and afterwards
    /// nothing in it is new.
    #[test]
    fn a_helper_builds_every_new_kernel_and_the_pass_is_unchanged() {
        if gpu().is_none() {
            return;
        }
        // A device of its own: the shared one's kernels were dispatched by other tests.
        let g = Gpu::new(&GpuOptions::from_env()).expect("second device on the test adapter");
        let (cin, h, w) = (16usize, 12usize, 20usize);
        let x = rand_vec(cin * h * w, 1);
        let x3 = ndarray::Array4::from_shape_vec((1, cin, h, w), x.clone()).unwrap();
        let tx = g.upload(&[1, cin, h, w], &x).unwrap();
        let mut rec = g.recorder();
        let mut convs = Vec::new();
        for (k, stride, seed) in [(3usize, 1usize, 2u64), (7, 2, 3)] {
            let spec = Conv2d::new().stride(stride).padding(k / 2).act(Act::Relu);
            let wv = rand_vec(32 * cin * k * k, seed);
            let wt = ConvWeights::upload_for(&g, [32, cin, k, k], 1, &wv, Some(&spec)).unwrap();
            let (oh, ow) = spec.out_hw(h, w, k, k).unwrap();
            let out = g.empty(&[1, 32, oh, ow], DType::F32).unwrap();
            spec.record(&mut rec, &tx, &wt, None, None, &out).unwrap();
            let w4 = ndarray::Array4::from_shape_vec((32, cin, k, k), wv).unwrap();
            convs.push((out, conv2d_ref(&spec, &x3, &w4, None, None), wt));
        }
        let (m, k, n) = (24usize, 40usize, 64usize);
        let (a, b) = (rand_vec(m * k, 4), rand_vec(k * n, 5));
        let pa = PackedRows::upload(&g, m, k, &a).unwrap();
        let tb = g.upload(&[k, n], &b).unwrap();
        let prod = g.empty(&[m, n], DType::F32).unwrap();
        Matmul::new().record_packed(&mut rec, &pa, &tb, None, &prod).unwrap();
        let soft = g.empty(&[m, n], DType::F32).unwrap();
        softmax(&mut rec, &prod, 1, &soft).unwrap();
        // The broadcast product, whose operands are texel bindings.
        let ta = g.upload(&[m, k], &a).unwrap();
        let plain = g.empty(&[m, n], DType::F32).unwrap();
        Matmul::new().record(&mut rec, &ta, &tb, None, &plain).unwrap();

        let specs = rec.new_kernels().to_vec();
        let keys: Vec<String> = specs.iter().map(|s| s.key.to_string()).collect();
        assert!(specs.len() >= MIN_NEW_KERNELS, "{keys:?}");
        let distinct: std::collections::HashSet<&String> = keys.iter().collect();
        assert_eq!(distinct.len(), specs.len(), "each kernel collected once: {keys:?}");
        assert!(specs.iter().all(|s| s.bindings[0].0 == 0 && s.bindings.len() >= 2), "params and storage in every spec");
        if crate::ops::bcast_supported(&g) {
            assert!(specs.iter().any(|s| s.bindings.iter().any(|b| b.1.is_none())), "a spec with texel bindings: {keys:?}");
        }
        let dev = g.warm_device();
        let (device, queue) = dev.open().expect("a helper's device");
        let mut modules = HashMap::new();
        for s in &specs {
            warm_one(&device, &queue, &mut modules, s, dev.checked_shaders).unwrap_or_else(|e| panic!("{}: {e}", s.key));
        }

        rec.submit().unwrap();
        for (out, want, _) in &convs {
            assert_close("conv", &g.read(out).unwrap(), want.as_slice().unwrap(), 1e-4);
        }
        let want = matmul_ref(&Matmul::new(), &a, &b, None, 1, m, k, n, false);
        assert_close("matmul", &g.read(&prod).unwrap(), &want, 1e-5);
        assert_close("texel matmul", &g.read(&plain).unwrap(), &want, 1e-5);
        assert_close("softmax", &g.read(&soft).unwrap(), &softmax_ref(&want, &[m, n], 1), 1e-5);
        assert!(specs.iter().all(|s| !g.pipelines.is_new(&s.key)), "dispatched kernels are no longer new");
    }
}
