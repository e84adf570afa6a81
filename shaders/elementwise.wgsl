// Elementwise kernels over flat arrays.
//   unary:  out[i] = f(x[i])                       (OP: see UnaryOp)
//   binary: out[i] = x[i] (+|*) y[(i / div) % modulo] (y[i] for same shapes)
// The broadcast rule covers same-shape operands (div 1, modulo n), per-sample
// per-channel gates such as SE (div H·W, modulo N·C), per-channel scales
// (div H·W, modulo C) and scalars (modulo 1).

// unary: 0 copy, 1 relu, 2 sigmoid, 3 gelu, 4 exp
override OP: u32 = 0u;
// binary: 0 add, 1 mul
override BOP: u32 = 0u;

// Params (group 0, binding 0) is generated from the Rust `Params` of src/ops/elementwise.rs.

@group(0) @binding(0) var<uniform> p: Params;
@group(0) @binding(1) var<storage, read> x: array<f32>;
@group(0) @binding(2) var<storage, read_write> out: array<f32>;
@group(0) @binding(3) var<storage, read> y: array<f32>;

@compute @workgroup_size(WG_1D)
fn unary(@builtin(global_invocation_id) gid: vec3<u32>, @builtin(num_workgroups) nwg: vec3<u32>) {
    let i = linear_index(gid, nwg);
    if i >= p.n {
        return;
    }
    let v = x[p.x_off + i];
    var r = v;
    switch OP {
        case 1u: { r = max(v, 0.0); }
        case 2u: { r = sigmoid(v); }
        case 3u: { r = gelu(v); }
        case 4u: { r = exp(v); }
        default: {}
    }
    out[p.out_off + i] = r;
}

@compute @workgroup_size(WG_1D)
fn binary(@builtin(global_invocation_id) gid: vec3<u32>, @builtin(num_workgroups) nwg: vec3<u32>) {
    let i = linear_index(gid, nwg);
    if i >= p.n {
        return;
    }
    let a = x[p.x_off + i];
    // The index into y: same shape, or a broadcast divided in float
    // arithmetic below 2^24, else as integers (uniform branches: a CPU
    // driver runs only the one taken, and divides integers lane by lane).
    var j = i;
    if p.mode == 1u {
        let q = div_small(p.base + i, p.div, p.inv_div);
        j = q - div_small(q, p.modulo, p.inv_modulo) * p.modulo;
    } else if p.mode == 2u {
        j = ((p.base + i) / p.div) % p.modulo;
    }
    let b = y[p.y_off + j];
    var r = a + b;
    if BOP == 1u {
        r = a * b;
    }
    out[p.out_off + i] = activate(r);
}
