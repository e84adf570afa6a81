//! Kernel-tuning probe: GEMM with B held in an rgba32float texture
//! ([K rows, N/4 texels]) instead of a storage buffer. Raw wgpu, outside the
//! recorder: `cargo run --release --example probe_tex -- FILE.wgsl TM COLS M N K`.

use heightformer::gpu::Gpu;
use wgpu::util::DeviceExt;

#[repr(C)]
#[derive(Clone, Copy, bytemuck::Pod, bytemuck::Zeroable)]
struct Params {
    m: u32,
    n: u32,
    k: u32,
    lda: u32,
}

fn main() {
    let a: Vec<String> = std::env::args().skip(1).collect();
    let wgsl = std::fs::read_to_string(&a[0]).unwrap();
    let num = |i: usize| a[i].parse::<usize>().unwrap();
    let (tm, cols, m, n, k) = (num(1), num(2), num(3), num(4), num(5));
    let g = Gpu::from_env().unwrap();
    let d = &g.device;
    let da: Vec<f32> = (0..m * k).map(|i| ((i * 7) % 13) as f32 * 0.1 - 0.6).collect();
    let db: Vec<f32> = (0..k * n).map(|i| ((i * 5) % 11) as f32 * 0.1 - 0.5).collect();
    let ab = d.create_buffer_init(&wgpu::util::BufferInitDescriptor { label: None, contents: bytemuck::cast_slice(&da), usage: wgpu::BufferUsages::STORAGE });
    let cb = d.create_buffer(&wgpu::BufferDescriptor { label: None, size: (m * n * 4) as u64, usage: wgpu::BufferUsages::STORAGE | wgpu::BufferUsages::COPY_SRC, mapped_at_creation: false });
    let pb = d.create_buffer_init(&wgpu::util::BufferInitDescriptor { label: None, contents: bytemuck::bytes_of(&Params { m: m as u32, n: n as u32, k: k as u32, lda: k as u32 }), usage: wgpu::BufferUsages::UNIFORM });
    let size = wgpu::Extent3d { width: (n / 4) as u32, height: k as u32, depth_or_array_layers: 1 };
    let tex = d.create_texture(&wgpu::TextureDescriptor { label: None, size, mip_level_count: 1, sample_count: 1, dimension: wgpu::TextureDimension::D2, format: wgpu::TextureFormat::Rgba32Float, usage: wgpu::TextureUsages::TEXTURE_BINDING | wgpu::TextureUsages::COPY_DST, view_formats: &[] });
    g.queue.write_texture(
        wgpu::TexelCopyTextureInfo { texture: &tex, mip_level: 0, origin: wgpu::Origin3d::ZERO, aspect: wgpu::TextureAspect::All },
        bytemuck::cast_slice(&db),
        wgpu::TexelCopyBufferLayout { offset: 0, bytes_per_row: Some((n * 4) as u32), rows_per_image: Some(k as u32) },
        size,
    );
    let view = tex.create_view(&Default::default());
    let module = unsafe { d.create_shader_module_trusted(wgpu::ShaderModuleDescriptor { label: None, source: wgpu::ShaderSource::Wgsl(wgsl.into()) }, wgpu::ShaderRuntimeChecks::unchecked()) };
    let pipe = d.create_compute_pipeline(&wgpu::ComputePipelineDescriptor { label: None, layout: None, module: &module, entry_point: Some("main"), compilation_options: Default::default(), cache: None });
    let bg = d.create_bind_group(&wgpu::BindGroupDescriptor {
        label: None,
        layout: &pipe.get_bind_group_layout(0),
        entries: &[
            wgpu::BindGroupEntry { binding: 0, resource: pb.as_entire_binding() },
            wgpu::BindGroupEntry { binding: 1, resource: ab.as_entire_binding() },
            wgpu::BindGroupEntry { binding: 2, resource: wgpu::BindingResource::TextureView(&view) },
            wgpu::BindGroupEntry { binding: 3, resource: cb.as_entire_binding() },
        ],
    });
    let cpu_s = || {
        let st = std::fs::read_to_string("/proc/self/stat").unwrap();
        let f: Vec<&str> = st.rsplit(')').next().unwrap().split_whitespace().collect();
        (f[11].parse::<f64>().unwrap() + f[12].parse::<f64>().unwrap()) / 100.0
    };
    let mut best = f64::MAX;
    let mut cpu = 0.0;
    for it in 0..5 {
        let c0 = cpu_s();
        let mut enc = d.create_command_encoder(&Default::default());
        {
            let mut pass = enc.begin_compute_pass(&Default::default());
            pass.set_pipeline(&pipe);
            pass.set_bind_group(0, &bg, &[]);
            pass.dispatch_workgroups(n.div_ceil(cols) as u32, m.div_ceil(tm) as u32, 1);
        }
        let t = std::time::Instant::now();
        g.queue.submit(Some(enc.finish()));
        d.poll(wgpu::PollType::wait_indefinitely()).unwrap();
        best = best.min(t.elapsed().as_secs_f64());
        if it > 0 {
            cpu += cpu_s() - c0;
        }
    }
    let flop = 2.0 * (m * n * k) as f64;
    println!("{:.1} GFLOP/s wall ({:.1} ms), {:.1} GFLOP per CPU-second", flop / best / 1e9, best * 1e3, flop / (cpu / 4.0) / 1e9);
    // Spot check.
    let rb = d.create_buffer(&wgpu::BufferDescriptor { label: None, size: (m * n * 4) as u64, usage: wgpu::BufferUsages::MAP_READ | wgpu::BufferUsages::COPY_DST, mapped_at_creation: false });
    let mut enc = d.create_command_encoder(&Default::default());
    enc.copy_buffer_to_buffer(&cb, 0, &rb, 0, (m * n * 4) as u64);
    g.queue.submit(Some(enc.finish()));
    rb.slice(..).map_async(wgpu::MapMode::Read, |_| {});
    d.poll(wgpu::PollType::wait_indefinitely()).unwrap();
    let c: Vec<f32> = bytemuck::cast_slice(&rb.slice(..).get_mapped_range().unwrap()).to_vec();
    let mut err = 0f64;
    for &(i, j) in &[(0usize, 0usize), (m - 1, n - 1), (m / 2, n / 3)] {
        let want: f64 = (0..k).map(|kk| da[i * k + kk] as f64 * db[kk * n + j] as f64).sum();
        err = err.max((c[i * n + j] as f64 - want).abs() / want.abs().max(1.0));
    }
    println!("spot error {err:.1e}");
}
