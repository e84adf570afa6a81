// Native float atomic variant of scatter.wgsl's scatter_cas (same bindings
// and meaning); needs the SHADER_FLOAT32_ATOMIC adapter feature.

// Params (group 0, binding 0) is generated from the Rust `Params` of src/ops/scatter.rs.

@group(0) @binding(0) var<uniform> p: Params;
@group(0) @binding(1) var<storage, read> feat: array<f32>;
@group(0) @binding(2) var<storage, read> weight: array<f32>;
@group(0) @binding(3) var<storage, read> cell: array<i32>;
@group(0) @binding(4) var<storage, read_write> out: array<atomic<f32>>;

@compute @workgroup_size(WG_1D)
fn main(@builtin(global_invocation_id) gid: vec3<u32>, @builtin(num_workgroups) nwg: vec3<u32>) {
    let i = linear_index(gid, nwg);
    if i >= p.points {
        return;
    }
    let target_cell = cell[i];
    if target_cell < 0 {
        return;
    }
    let w = weight[i];
    let src = i % p.s;
    for (var ch = 0u; ch < p.c; ch++) {
        atomicAdd(&out[ch * p.cells + u32(target_cell)], w * feat[ch * p.s + src]);
    }
}
