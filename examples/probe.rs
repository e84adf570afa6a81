//! Times a GEMM-shaped WGSL kernel read from a file at run time, for kernel
//! tuning without rebuilding: bindings as in shaders/matmul.wgsl (params, A,
//! B, bias, C). `cargo run --release --example probe -- FILE.wgsl TM COLS M N K [ITERS]`
//! where TM is rows per workgroup and COLS columns per workgroup.

use heightformer::gpu::{DType, Gpu, KernelKey, ShaderSource};

#[repr(C)]
#[derive(Clone, Copy, bytemuck::Pod, bytemuck::Zeroable)]
struct Params {
    m: u32,
    n: u32,
    k: u32,
    alpha: f32,
    lda: u32,
    ldb: u32,
    ldc: u32,
    a_batch: u32,
    b_batch: u32,
    c_batch: u32,
    a_off: u32,
    b_off: u32,
    c_off: u32,
    bias_off: u32,
}

fn main() {
    let a: Vec<String> = std::env::args().skip(1).collect();
    let text: &'static str = Box::leak(std::fs::read_to_string(&a[0]).unwrap().into_boxed_str());
    let common = include_str!("../shaders/common.wgsl");
    let wgsl: &'static str = Box::leak(format!("{common}{text}").into_boxed_str());
    let num = |i: usize| a[i].parse::<usize>().unwrap();
    let (tm, cols, m, n, k) = (num(1), num(2), num(3), num(4), num(5));
    let iters = a.get(6).map(|s| s.parse().unwrap()).unwrap_or(5);
    let g = Gpu::from_env().unwrap();
    let src = ShaderSource { name: "probe", wgsl };
    let key = KernelKey::new(&src, "main").with("B_VEC4", 1);
    let da: Vec<f32> = (0..m * k).map(|i| ((i * 7) % 13) as f32 * 0.1 - 0.6).collect();
    let db: Vec<f32> = (0..k * n).map(|i| ((i * 5) % 11) as f32 * 0.1 - 0.5).collect();
    let ta = g.upload(&[m, k], &da).unwrap();
    let tb = g.upload(&[k, n], &db).unwrap();
    let bias = g.upload(&[n], &vec![0.0; n]).unwrap();
    let tc = g.empty(&[m, n], DType::F32).unwrap();
    let p = Params { m: m as u32, n: n as u32, k: k as u32, alpha: 1.0, lda: k as u32, ldb: n as u32, ldc: n as u32, a_batch: 0, b_batch: 0, c_batch: 0, a_off: 0, b_off: 0, c_off: 0, bias_off: 0 };
    let groups = [n.div_ceil(cols) as u32, m.div_ceil(tm) as u32, 1];
    // CPU time of the whole process (all driver threads), in seconds: on a
    // shared machine it moves less than wall time.
    fn cpu_s() -> f64 {
        let st = std::fs::read_to_string("/proc/self/stat").unwrap();
        let f: Vec<&str> = st.rsplit(')').next().unwrap().split_whitespace().collect();
        (f[11].parse::<f64>().unwrap() + f[12].parse::<f64>().unwrap()) / 100.0
    }
    let mut best = f64::MAX;
    let mut cpu = 0.0;
    for it in 0..iters + 1 {
        let c0 = cpu_s();
        let mut rec = g.recorder();
        rec.dispatch(&src, &key, &p, &[(&ta).into(), (&tb).into(), (&bias).into(), (&tc).into(), (&ta).into()], groups).unwrap();
        let t = std::time::Instant::now();
        rec.submit().unwrap();
        best = best.min(t.elapsed().as_secs_f64());
        if it > 0 {
            cpu += cpu_s() - c0;
        }
    }
    let cpu = cpu / iters as f64;
    let c = g.read(&tc).unwrap();
    // Spot-check a few entries against the definition.
    let mut err = 0f64;
    for &(i, j) in &[(0usize, 0usize), (m - 1, n - 1), (m / 2, n / 3), (1, n - 2)] {
        let want: f64 = (0..k).map(|kk| da[i * k + kk] as f64 * db[kk * n + j] as f64).sum();
        err = err.max((c[i * n + j] as f64 - want).abs() / want.abs().max(1.0));
    }
    let flop = 2.0 * (m * n * k) as f64;
    println!("{:.1} GFLOP/s wall ({:.1} ms), {:.1} GFLOP per CPU-second, spot error {err:.1e}", flop / best / 1e9, best * 1e3, flop / cpu / 1e9);
}
