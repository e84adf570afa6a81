// Shared by every kernel; put in front of the kernel's own source when it is
// compiled (src/gpu/pipeline.rs), followed by `const WG_1D` (the workgroup
// size of one-dimensional kernels, from Rust) and the kernel's `Params`
// struct (generated from its Rust declaration).

// 0 none, 1 relu, 2 sigmoid, 3 gelu (erf form, as torch.nn.GELU()).
override ACT: u32 = 0u;

// Chebyshev fit of erfc with fractional error below 1.2e-7 everywhere, so
// GELU agrees with PyTorch's erf-based GELU to f32 precision.
fn erf4(x: vec4<f32>) -> vec4<f32> {
    let z = abs(x);
    let t = 1.0 / (1.0 + 0.5 * z);
    let r = t * exp(-z * z - 1.26551223 + t * (1.00002368 + t * (0.37409196 + t * (0.09678418
        + t * (-0.18628806 + t * (0.27886807 + t * (-1.13520398 + t * (1.48851587
        + t * (-0.82215223 + t * 0.17087277)))))))));
    return select(r - 1.0, 1.0 - r, x >= vec4<f32>(0.0));
}

// GELU, erf form (torch.nn.GELU()).
fn gelu4(x: vec4<f32>) -> vec4<f32> {
    return 0.5 * x * (1.0 + erf4(x * 0.70710678118654752));
}

fn gelu(x: f32) -> f32 {
    return gelu4(vec4<f32>(x)).x;
}

// n / size for n up to 2^24 without an integer division (CPU drivers divide
// integers one lane at a time): the float quotient is within one of the true
// one, and one step corrects it.
fn div_small(n: u32, size: u32, inv: f32) -> u32 {
    let q = u32(f32(n) * inv);
    let r = i32(n) - i32(q * size);
    return select(select(q, q + 1u, r >= i32(size)), q - 1u, r < 0);
}

fn sigmoid(x: f32) -> f32 {
    return 1.0 / (1.0 + exp(-x));
}

fn activate(x: f32) -> f32 {
    return activate_by(x, ACT);
}

// The activation chosen at run time (the broadcast kernels' epilogue).
fn activate_by(x: f32, act: u32) -> f32 {
    switch act {
        case 1u: { return max(x, 0.0); }
        case 2u: { return sigmoid(x); }
        case 3u: { return gelu(x); }
        default: { return x; }
    }
}

// activate_by on four values.
fn activate4_by(x: vec4<f32>, act: u32) -> vec4<f32> {
    switch act {
        case 1u: { return max(x, vec4<f32>(0.0)); }
        case 2u: { return 1.0 / (1.0 + exp(-x)); }
        case 3u: { return gelu4(x); }
        default: { return x; }
    }
}

// Index of a one-dimensional kernel's invocation (WG_1D lanes per workgroup),
// with the workgroups spread over x and y when there are more than one
// dimension allows (see grid_1d in src/ops/mod.rs).
fn linear_index(gid: vec3<u32>, nwg: vec3<u32>) -> u32 {
    return gid.x + gid.y * nwg.x * WG_1D;
}
