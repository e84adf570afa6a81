// Softmax along one axis of a tensor viewed as [outer, axis, inner]; one
// invocation per (outer, inner) line, max-subtracted for range safety.

// Params (group 0, binding 0) is generated from the Rust `Params` of src/ops/softmax.rs.

@group(0) @binding(0) var<uniform> p: Params;
@group(0) @binding(1) var<storage, read> x: array<f32>;
@group(0) @binding(2) var<storage, read_write> out: array<f32>;

@compute @workgroup_size(WG_1D)
fn main(@builtin(global_invocation_id) gid: vec3<u32>, @builtin(num_workgroups) nwg: vec3<u32>) {
    let line = linear_index(gid, nwg);
    if line >= p.outer * p.inner {
        return;
    }
    let base = (line / p.inner) * p.axis * p.inner + line % p.inner;
    var m = -3.402823466e38;
    for (var a = 0u; a < p.axis; a++) {
        m = max(m, x[base + a * p.inner]);
    }
    var s = 0.0;
    for (var a = 0u; a < p.axis; a++) {
        s += exp(x[base + a * p.inner] - m);
    }
    let inv = 1.0 / s;
    for (var a = 0u; a < p.axis; a++) {
        out[base + a * p.inner] = exp(x[base + a * p.inner] - m) * inv;
    }
}
