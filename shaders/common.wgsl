// Shared by every kernel that fuses an activation. Prepended to the kernel's
// own source when it is compiled.

// 0 none, 1 relu, 2 sigmoid, 3 gelu (erf form, as torch.nn.GELU()).
override ACT: u32 = 0u;

fn erf_approx(x: f32) -> f32 {
    // Chebyshev fit of erfc with fractional error below 1.2e-7 everywhere,
    // so GELU agrees with PyTorch's erf-based GELU to f32 precision.
    let z = abs(x);
    let t = 1.0 / (1.0 + 0.5 * z);
    let r = t * exp(-z * z - 1.26551223 + t * (1.00002368 + t * (0.37409196 + t * (0.09678418
        + t * (-0.18628806 + t * (0.27886807 + t * (-1.13520398 + t * (1.48851587
        + t * (-0.82215223 + t * 0.17087277)))))))));
    return select(r - 1.0, 1.0 - r, x >= 0.0);
}

fn sigmoid(x: f32) -> f32 {
    return 1.0 / (1.0 + exp(-x));
}

fn activate(x: f32) -> f32 {
    switch ACT {
        case 1u: { return max(x, 0.0); }
        case 2u: { return sigmoid(x); }
        case 3u: { return 0.5 * x * (1.0 + erf_approx(x * 0.70710678118654752)); }
        default: { return x; }
    }
}
