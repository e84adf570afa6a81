// Elementwise kernels over flat arrays.
//   unary:  out[i] = f(x[i])                       (OP: see UnaryOp)
//   binary: out[i] = x[i] (+|*) y[(i / div) % modulo]
// The broadcast rule covers same-shape operands (div 1, modulo n), per-sample
// per-channel gates such as SE (div H·W, modulo N·C), per-channel scales
// (div H·W, modulo C) and scalars (modulo 1).

// unary: 0 copy, 1 relu, 2 sigmoid, 3 gelu, 4 exp
override OP: u32 = 0u;
// binary: 0 add, 1 mul
override BOP: u32 = 0u;

struct Params {
    n: u32,
    div: u32,
    modulo: u32,
    x_off: u32,
    y_off: u32,
    out_off: u32,
    // Index of the window's first element in the whole tensor, so broadcasts
    // stay aligned when a large tensor is processed in windows.
    base: u32,
    _pad: u32,
}

@group(0) @binding(0) var<uniform> p: Params;
@group(0) @binding(1) var<storage, read> x: array<f32>;
@group(0) @binding(2) var<storage, read_write> out: array<f32>;
@group(0) @binding(3) var<storage, read> y: array<f32>;

fn index(gid: vec3<u32>, nwg: vec3<u32>) -> u32 {
    return gid.x + gid.y * nwg.x * 256u;
}

@compute @workgroup_size(256)
fn unary(@builtin(global_invocation_id) gid: vec3<u32>, @builtin(num_workgroups) nwg: vec3<u32>) {
    let i = index(gid, nwg);
    if i >= p.n {
        return;
    }
    let v = x[p.x_off + i];
    var r = v;
    switch OP {
        case 1u: { r = max(v, 0.0); }
        case 2u: { r = sigmoid(v); }
        case 3u: { r = 0.5 * v * (1.0 + erf_approx(v * 0.70710678118654752)); }
        case 4u: { r = exp(v); }
        default: {}
    }
    out[p.out_off + i] = r;
}

@compute @workgroup_size(256)
fn binary(@builtin(global_invocation_id) gid: vec3<u32>, @builtin(num_workgroups) nwg: vec3<u32>) {
    let i = index(gid, nwg);
    if i >= p.n {
        return;
    }
    let a = x[p.x_off + i];
    let b = y[p.y_off + ((p.base + i) / p.div) % p.modulo];
    var r = a + b;
    if BOP == 1u {
        r = a * b;
    }
    out[p.out_off + i] = activate(r);
}
