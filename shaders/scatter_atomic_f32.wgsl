// Native float atomic variant of scatter.wgsl's scatter_cas (same bindings
// and meaning); needs the SHADER_FLOAT32_ATOMIC adapter feature.

struct Params {
    points: u32,
    c: u32,
    s: u32,
    cells: u32,
    intervals: u32,
    _p0: u32,
    _p1: u32,
    _p2: u32,
}

@group(0) @binding(0) var<uniform> p: Params;
@group(0) @binding(1) var<storage, read> feat: array<f32>;
@group(0) @binding(2) var<storage, read> weight: array<f32>;
@group(0) @binding(3) var<storage, read> cell: array<i32>;
@group(0) @binding(4) var<storage, read_write> out: array<atomic<f32>>;

@compute @workgroup_size(256)
fn main(@builtin(global_invocation_id) gid: vec3<u32>, @builtin(num_workgroups) nwg: vec3<u32>) {
    let i = gid.x + gid.y * nwg.x * 256u;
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
