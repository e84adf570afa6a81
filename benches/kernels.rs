//! Kernel throughput on the adapter chosen from the environment
//! (`HEIGHTFORMER_ADAPTER`, `HEIGHTFORMER_CPU`): GEMM and conv2d in GFLOP/s
//! (criterion's "elem/s" counts flops here), scatter in points/s.
//!
//! `cargo bench --bench kernels` (add `-- gemm` to pick one).

use criterion::{criterion_group, criterion_main, Criterion, Throughput};
use heightformer::gpu::{DType, Gpu};
use heightformer::ops::matmul::Matmul;

fn gpu() -> &'static Gpu {
    static G: std::sync::OnceLock<Gpu> = std::sync::OnceLock::new();
    G.get_or_init(|| {
        let g = Gpu::from_env().expect("no GPU adapter");
        eprintln!("adapter: {}", g.describe());
        g
    })
}

fn data(n: usize) -> Vec<f32> {
    (0..n).map(|i| ((i * 7919 % 1000) as f32 / 1000.0) - 0.5).collect()
}

fn gemm(c: &mut Criterion) {
    let g = gpu();
    let mut grp = c.benchmark_group("gemm");
    grp.sample_size(10);
    for &(m, k, n) in &[(1024usize, 1024usize, 1024usize)] {
        let a = g.upload(&[m, k], &data(m * k)).unwrap();
        let b = g.upload(&[k, n], &data(k * n)).unwrap();
        let out = g.empty(&[m, n], DType::F32).unwrap();
        grp.throughput(Throughput::Elements((2 * m * n * k) as u64));
        grp.bench_function(format!("{m}x{k}x{n}"), |bch| {
            bch.iter(|| {
                let mut rec = g.recorder();
                Matmul::new().record(&mut rec, &a, &b, None, &out).unwrap();
                rec.submit().unwrap();
            })
        });
    }
    grp.finish();
}

criterion_group!(benches, gemm);
criterion_main!(benches);
