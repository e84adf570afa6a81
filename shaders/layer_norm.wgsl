// Layer normalisation over the last dimension of [rows, d], with affine
// weight and bias; one invocation per row. Mean first, then the centred
// variance, as PyTorch computes it (biased variance, eps inside the root).

// Params (group 0, binding 0) is generated from the Rust `Params` of src/ops/layer_norm.rs.

@group(0) @binding(0) var<uniform> p: Params;
@group(0) @binding(1) var<storage, read> x: array<f32>;
@group(0) @binding(2) var<storage, read> gamma: array<f32>;
@group(0) @binding(3) var<storage, read> beta: array<f32>;
@group(0) @binding(4) var<storage, read_write> out: array<f32>;

@compute @workgroup_size(WG_1D)
fn main(@builtin(global_invocation_id) gid: vec3<u32>, @builtin(num_workgroups) nwg: vec3<u32>) {
    let row = linear_index(gid, nwg);
    if row >= p.rows {
        return;
    }
    let base = row * p.d;
    var s = 0.0;
    for (var i = 0u; i < p.d; i++) {
        s += x[base + i];
    }
    let mean = s / f32(p.d);
    var v = 0.0;
    for (var i = 0u; i < p.d; i++) {
        let c = x[base + i] - mean;
        v = fma(c, c, v);
    }
    let rstd = inverseSqrt(v / f32(p.d) + p.eps);
    for (var i = 0u; i < p.d; i++) {
        out[base + i] = (x[base + i] - mean) * rstd * gamma[i] + beta[i];
    }
}
