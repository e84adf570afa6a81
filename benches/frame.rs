//! End-to-end frame time of a model, with the per-stage GPU breakdown
//! (timestamp queries, where the adapter has them) and the peak GPU memory.
//!
//! ```text
//! cargo bench --bench frame                      # the shipped model
//! HEIGHTFORMER_WEIGHTS=DIR cargo bench --bench frame
//! HEIGHTFORMER_BENCH_FRAMES=10 ...               # frames to time (default 5)
//! ```
//! The input is a deterministic synthetic picture; the camera is the DAIR-V2X-I
//! fixture's. The first frame (pipeline creation, allocation) is reported apart.
//!
//! Built with `--features onnxruntime` and with `model.onnx` in the weights
//! folder, onnxruntime (all cores) runs the same input in the same process
//! after the engine, and the ratio of the two medians is printed.

use std::path::PathBuf;
use std::sync::Arc;
use std::time::Instant;

use heightformer::camera::read_dair_calib;
use heightformer::gpu::Gpu;
use heightformer::model::{CameraInputs, Network};

fn main() {
    // `cargo bench` passes --bench; nothing to parse.
    let root = PathBuf::from(env!("CARGO_MANIFEST_DIR"));
    let weights = std::env::var_os("HEIGHTFORMER_WEIGHTS").map(PathBuf::from).unwrap_or(root.join("weights/heightformer-tiny-synth"));
    let frames: usize = std::env::var("HEIGHTFORMER_BENCH_FRAMES").ok().and_then(|v| v.parse().ok()).unwrap_or(5);
    let gpu = Arc::new(Gpu::from_env().expect("no GPU adapter"));
    println!("adapter: {}", gpu.describe());
    let t = Instant::now();
    let net = match Network::load(gpu.clone(), &weights) {
        Ok(n) => n,
        Err(e) => {
            eprintln!("cannot load {}: {e}", weights.display());
            std::process::exit(2);
        }
    };
    println!(
        "model: {} ({}x{} input), loaded in {:.2} s",
        net.name,
        net.config.image.width,
        net.config.image.height,
        t.elapsed().as_secs_f64()
    );
    let fx = root.join("python/tests/fixtures/dair");
    let calib = read_dair_calib(&fx.join("camera_intrinsic.json"), &fx.join("virtuallidar_to_camera.json")).unwrap();
    let t = Instant::now();
    let cam = net.camera_state(&CameraInputs::from_calib(&calib, (1080, 1920), &net.config).unwrap()).unwrap();
    println!("camera state (gates, geometry, pooling plan): {:.1} ms", t.elapsed().as_secs_f64() * 1e3);
    let (h, w) = (net.config.image.height, net.config.image.width);
    let input: Vec<f32> = (0..3 * h * w).map(|i| ((i * 2654435761usize) % 1000) as f32 / 500.0 - 1.0).collect();

    let t = Instant::now();
    let first = net.run(&input, &cam, false).unwrap();
    println!("first frame: {:.1} ms ({} boxes)", t.elapsed().as_secs_f64() * 1e3, first.detections.len());
    // On CPU drivers the first frame's stage times are mostly shader compilation
    // (at first dispatch); with HEIGHTFORMER_PROFILE_LAYERS=1 per layer, =kernels per dispatch.
    if std::env::var_os("HEIGHTFORMER_BENCH_FIRST").is_some() {
        for (name, ms) in &first.captured.timings {
            println!("first frame {name:<40} {ms:>10.1} ms");
        }
    }
    let copied = gpu.stats().texel_bytes_copied;
    let mut times = Vec::new();
    let mut stages: Vec<(String, f64)> = Vec::new();
    for _ in 0..frames {
        let t = Instant::now();
        let out = net.run(&input, &cam, false).unwrap();
        times.push(t.elapsed().as_secs_f64() * 1e3);
        for (i, (name, ms)) in out.captured.timings.iter().enumerate() {
            if stages.len() <= i {
                stages.push((name.clone(), 0.0));
            }
            stages[i].1 += ms / frames as f64;
        }
    }
    times.sort_by(|a, b| a.total_cmp(b));
    let mean = times.iter().sum::<f64>() / times.len() as f64;
    println!(
        "frame time over {frames} frames: mean {mean:.1} ms, median {:.1} ms, min {:.1} ms, max {:.1} ms",
        times[times.len() / 2],
        times[0],
        times[times.len() - 1]
    );
    // Operands the CPU drivers' kernels read as texels, copied in each pass
    // (constants are bound in place).
    let copied = (gpu.stats().texel_bytes_copied - copied) as f64 / frames as f64;
    println!("texel copies per frame: {:.1} MB", copied / 1e6);
    if stages.is_empty() {
        println!("(no timestamp queries on this adapter: no per-stage breakdown)");
    } else {
        let total: f64 = stages.iter().map(|s| s.1).sum();
        println!("{:<14} {:>10} {:>7}", "stage", "GPU ms", "share");
        for (name, ms) in &stages {
            println!("{name:<14} {ms:>10.2} {:>6.1}%", 100.0 * ms / total);
        }
        println!("{:<14} {total:>10.2}", "total");
    }
    #[cfg(feature = "onnxruntime")]
    onnxruntime(&weights, &input, &cam.inputs, frames, times[times.len() / 2]);
    let s = gpu.stats();
    println!(
        "peak GPU memory allocated: {:.1} MiB in {} buffers; {} pipelines",
        s.bytes_allocated as f64 / (1 << 20) as f64,
        s.buffers_created,
        s.pipelines_created
    );
}

#[cfg(feature = "onnxruntime")]
fn onnxruntime(weights: &std::path::Path, input: &[f32], cam: &heightformer::model::CameraInputs, frames: usize, engine_ms: f64) {
    if !weights.join(heightformer::onnx::ONNX_FILE).is_file() {
        println!("onnxruntime: no {} in {}; not timed", heightformer::onnx::ONNX_FILE, weights.display());
        return;
    }
    let mut net = heightformer::onnx::OnnxNetwork::load(weights, None).expect("onnxruntime session");
    let t = Instant::now();
    let first = net.run(input, cam, false).unwrap();
    println!("onnxruntime first frame: {:.1} ms ({} boxes)", t.elapsed().as_secs_f64() * 1e3, first.detections.len());
    let mut times: Vec<f64> = (0..frames)
        .map(|_| {
            let t = Instant::now();
            net.run(input, cam, false).unwrap();
            t.elapsed().as_secs_f64() * 1e3
        })
        .collect();
    times.sort_by(|a, b| a.total_cmp(b));
    let median = times[times.len() / 2];
    println!(
        "onnxruntime frame time over {frames} frames: mean {:.1} ms, median {median:.1} ms, min {:.1} ms ({})",
        times.iter().sum::<f64>() / frames as f64,
        times[0],
        heightformer::onnx::OnnxNetwork::describe_library()
    );
    println!("engine / onnxruntime (medians): {:.2}x", engine_ms / median);
}
