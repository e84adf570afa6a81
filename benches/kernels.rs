//! Kernel throughput on the adapter chosen from the environment
//! (`HEIGHTFORMER_ADAPTER`, `HEIGHTFORMER_CPU`): GEMM and conv2d in GFLOP/s
//! (criterion's "elem/s" counts flops here), scatter in points/s.
//!
//! `cargo bench --bench kernels` (add `-- gemm` to pick one).

use criterion::{criterion_group, criterion_main, Criterion, Throughput};
use heightformer::gpu::{DType, Gpu};
use heightformer::ops::conv::{Conv2d, ConvWeights};
use heightformer::ops::matmul::{Matmul, PackedRows};
use heightformer::ops::scatter::{scatter_add, segment_sum, AtomicMode, Intervals};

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
    {
        let &(m, k, n) = &(1024usize, 1024usize, 1024usize);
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
        // A packed four rows per vec4, as constant operands (weights) are.
        let pa = PackedRows::upload(g, m, k, &data(m * k)).unwrap();
        grp.bench_function(format!("{m}x{k}x{n} packed A"), |bch| {
            bch.iter(|| {
                let mut rec = g.recorder();
                Matmul::new().record_packed(&mut rec, &pa, &b, None, &out).unwrap();
                rec.submit().unwrap();
            })
        });
    }
    grp.finish();
}

fn conv(c: &mut Criterion) {
    let g = gpu();
    let mut grp = c.benchmark_group("conv2d");
    grp.sample_size(10);
    // 3x3, 128 -> 128 channels, 80x144 output (padding 1) as the model runs
    // it (Winograd under CPU tuning) and with the direct kernel, and the 1x1
    // case. And the 7x7 stride-2 stems of the shipped model, the BEV trunk's
    // and the image backbone's (output sizes). Throughput counts direct-convolution FLOPs throughout.
    for &(k, s, cin, cout, h, w, direct) in &[
        (3usize, 1usize, 128usize, 128usize, 80usize, 144usize, false),
        (3, 1, 128, 128, 80, 144, true),
        (3, 1, 32, 32, 96, 176, true),
        (1, 1, 128, 128, 80, 144, false),
        (7, 2, 48, 48, 64, 64, false),
        (7, 2, 3, 32, 192, 352, false),
    ] {
        let x = g.upload(&[1, cin, h * s, w * s], &data(cin * h * w * s * s)).unwrap();
        let spec = Conv2d::new().padding(k / 2).stride(s);
        let dims = [cout, cin, k, k];
        let wt = if direct {
            ConvWeights::upload(g, dims, 1, &data(cout * cin * k * k))
        } else {
            ConvWeights::upload_for(g, dims, 1, &data(cout * cin * k * k), Some(&spec))
        }
        .unwrap();
        let b = g.upload(&[cout], &data(cout)).unwrap();
        let out = g.empty(&[1, cout, h, w], DType::F32).unwrap();
        grp.throughput(Throughput::Elements((2 * cout * cin * k * k * h * w) as u64));
        let stride = if s > 1 { format!(" s{s}") } else { String::new() };
        let path = if direct {
            " direct"
        } else if wt.runs_winograd() {
            " winograd"
        } else {
            ""
        };
        grp.bench_function(format!("{k}x{k}{stride} {cin}->{cout} {h}x{w}{path}"), |bch| {
            bch.iter(|| {
                let mut rec = g.recorder();
                spec.record(&mut rec, &x, &wt, Some(&b), None, &out).unwrap();
                rec.submit().unwrap();
            })
        });
    }
    grp.finish();
}

/// Voxel pooling shapes of the shipped model: 48 bins over a 36x64 feature
/// map (110 592 points), 48 channels, a 128x128 grid; a quarter dropped.
fn scatter(c: &mut Criterion) {
    let g = gpu();
    let (d, hw, ch, cells) = (48usize, 36 * 64usize, 48usize, 128 * 128usize);
    let points = d * hw;
    let cell: Vec<i32> = (0..points).map(|p| if p % 4 == 3 { -1 } else { ((p * 2654435761usize) % cells) as i32 }).collect();
    let feat = g.upload(&[ch, hw], &data(ch * hw)).unwrap();
    let weight = g.upload(&[points], &data(points)).unwrap();
    let tcell = g.upload_i32(&[points], &cell).unwrap();
    let iv = Intervals::from_cells(&cell, hw);
    let order = g.upload_u32(&[iv.order.len(), 2], iv.order.as_flattened()).unwrap();
    let flat: Vec<u32> = iv.intervals.iter().flatten().copied().collect();
    let intervals = g.upload_u32(&[iv.intervals.len(), 4], &flat).unwrap();
    let out = g.empty(&[ch, cells], DType::F32).unwrap();
    let mut grp = c.benchmark_group("scatter");
    grp.sample_size(10);
    grp.throughput(Throughput::Elements(points as u64));
    let mut modes = vec![("cas", AtomicMode::CompareExchange)];
    if g.has_float_atomics() {
        modes.push(("native", AtomicMode::Native));
    }
    for (name, mode) in modes {
        grp.bench_function(format!("atomic {name} {points} points x {ch} ch"), |bch| {
            bch.iter(|| {
                let mut rec = g.recorder();
                rec.zero(&out);
                scatter_add(&mut rec, mode, &feat, &weight, &tcell, &out).unwrap();
                rec.submit().unwrap();
            })
        });
    }
    grp.bench_function(format!("segment sum {points} points x {ch} ch"), |bch| {
        bch.iter(|| {
            let mut rec = g.recorder();
            segment_sum(&mut rec, &feat, &weight, &order, &intervals, &out).unwrap();
            rec.submit().unwrap();
        })
    });
    grp.finish();
}

criterion_group!(benches, gemm, conv, scatter);
criterion_main!(benches);
