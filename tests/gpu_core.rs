//! The GPU core on the adapter from the environment (lavapipe in CI): buffer
//! reuse, the pipeline cache, one submit per pass, capture, and errors for bad
//! arguments instead of validation aborts.

use heightformer::gpu::{DType, Gpu, GpuError, GpuOptions};
use heightformer::ops::conv::{Conv2d, ConvWeights};
use heightformer::ops::elementwise::{unary, Unary};
use heightformer::ops::softmax::softmax;
use heightformer::ops::Act;

/// Under `CI=true` a missing adapter fails the test; elsewhere it skips.
fn gpu() -> Option<Gpu> {
    match Gpu::new(&GpuOptions::from_env()) {
        Ok(g) => Some(g),
        Err(e) if std::env::var("CI").is_ok_and(|v| v == "true" || v == "1") => panic!("CI=true and no GPU adapter: {e}"),
        Err(e) => {
            eprintln!("skipping GPU test: {e}");
            None
        }
    }
}

fn pass(g: &Gpu, x: &heightformer::Tensor, w: &ConvWeights, capture: bool) -> heightformer::gpu::Captured {
    let mut rec = g.recorder().with_capture(capture);
    let a = g.empty(&[1, 8, 16, 16], DType::F32).unwrap();
    Conv2d::new().padding(1).act(Act::Relu).record(&mut rec, x, w, None, None, &a).unwrap();
    rec.stage("conv", &a);
    let b = g.empty(&[1, 8, 16, 16], DType::F32).unwrap();
    softmax(&mut rec, &a, 1, &b).unwrap();
    rec.stage("softmax", &b);
    rec.read_back("out", &b);
    rec.submit().unwrap()
}

#[test]
fn repeated_pass_allocates_nothing_and_submits_once() {
    let Some(g) = gpu() else { return };
    let x = g.upload(&[1, 4, 16, 16], &vec![0.5; 4 * 256]).unwrap();
    let w = ConvWeights::upload(&g, [8, 4, 3, 3], 1, &(0..288).map(|i| (i % 7) as f32 * 0.1 - 0.3).collect::<Vec<_>>()).unwrap();
    let first = pass(&g, &x, &w, false);
    let s1 = g.stats();
    let second = pass(&g, &x, &w, false);
    let s2 = g.stats();
    assert_eq!(s2.buffers_created, s1.buffers_created, "second pass created buffers");
    assert_eq!(s2.pipelines_created, s1.pipelines_created, "second pass created pipelines");
    assert_eq!(s2.submits, s1.submits + 1, "one pass is one submit");
    assert_eq!(first.get("out").unwrap().1, second.get("out").unwrap().1);
    // Softmax over channels sums to one at every pixel.
    let (_, out) = second.get("out").unwrap();
    for p in 0..256 {
        let s: f32 = (0..8).map(|c| out[c * 256 + p]).sum();
        assert!((s - 1.0).abs() < 1e-5);
    }
}

#[test]
fn capture_mode_copies_named_stages() {
    let Some(g) = gpu() else { return };
    let x = g.upload(&[1, 4, 16, 16], &vec![0.25; 4 * 256]).unwrap();
    let w = ConvWeights::upload(&g, [8, 4, 3, 3], 1, &[0.1; 288]).unwrap();
    let off = pass(&g, &x, &w, false);
    assert!(off.get("conv").is_none(), "stages are not copied outside capture mode");
    let on = pass(&g, &x, &w, true);
    let names: Vec<&str> = on.tensors.iter().map(|t| t.0.as_str()).collect();
    assert_eq!(names, ["conv", "softmax", "out"]);
    let (shape, conv) = on.get("conv").unwrap();
    assert_eq!(shape, [1, 8, 16, 16]);
    // Interior pixel: 4 channels × 9 taps × 0.25 × 0.1.
    assert!((conv[8 * 16 + 8] - 0.9).abs() < 1e-6);
    // Corner: 4 taps inside.
    assert!((conv[0] - 0.4).abs() < 1e-6);
}

#[test]
fn binding_too_large_is_an_error_not_an_abort() {
    let Some(g) = gpu() else { return };
    let n = (g.max_binding() / 4) as usize + 1024;
    if (n as u64 * 4) > g.limits().max_buffer_size {
        return;
    }
    let x = g.empty(&[n / 1024, 1024], DType::F32).unwrap();
    let y = g.empty(&[n / 1024, 1024], DType::F32).unwrap();
    let mut rec = g.recorder();
    let e = softmax(&mut rec, &x, 1, &y).unwrap_err();
    assert!(matches!(e, GpuError::BindingTooLarge { .. }), "{e}");
    assert!(e.to_string().contains("max_storage_buffer_binding_size"), "{e}");
    // The device is still usable afterwards.
    let a = g.upload(&[4], &[-1.0, 2.0, -3.0, 4.0]).unwrap();
    let b = g.empty(&[4], DType::F32).unwrap();
    let mut rec = g.recorder();
    unary(&mut rec, Unary::Relu, &a, &b).unwrap();
    rec.submit().unwrap();
    assert_eq!(g.read(&b).unwrap(), [0.0, 2.0, 0.0, 4.0]);
}

#[test]
fn oversized_buffer_and_bad_upload_are_errors() {
    let Some(g) = gpu() else { return };
    let huge = g.limits().max_buffer_size as usize / 4 + 1;
    assert!(matches!(g.empty(&[huge], DType::F32), Err(GpuError::BufferTooLarge { .. })));
    assert!(matches!(g.upload(&[3, 3], &[1.0; 8]), Err(GpuError::Shape { .. })));
}

#[test]
fn adapter_filter_that_matches_nothing_is_a_clear_error() {
    let opts = GpuOptions { adapter_filter: Some("no-such-adapter-xyz".into()), ..GpuOptions::from_env() };
    match Gpu::new(&opts) {
        Err(GpuError::NoAdapter(msg)) => assert!(msg.contains("no-such-adapter-xyz"), "{msg}"),
        Err(e) => panic!("unexpected error {e}"),
        Ok(_) => panic!("a filter matching nothing must fail"),
    }
}
