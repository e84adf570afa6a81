// Pooling of weighted point features into a grid (voxel pooling).
// Point p carries weight w[p] and reads feature column src = p % s of
// feat [c, s]; it lands in cell[p] of out [c, cells] (cell < 0: dropped).
//
//   scatter_cas: atomic add through a compare-exchange loop on the bits, for
//                adapters without native float atomics;
//   segment_sum: no atomics: points pre-sorted by cell, one invocation per
//                (interval, channel) sums its interval in a fixed order.
// The native atomic<f32> variant lives in scatter_atomic_f32.wgsl, which only
// compiles where the adapter offers the feature.

// Params (group 0, binding 0) is generated from the Rust `Params` of src/ops/scatter.rs.

@group(0) @binding(0) var<uniform> p: Params;
@group(0) @binding(1) var<storage, read> feat: array<f32>;
@group(0) @binding(2) var<storage, read> weight: array<f32>;
@group(0) @binding(3) var<storage, read> cell: array<i32>;
@group(0) @binding(4) var<storage, read_write> out_bits: array<atomic<u32>>;

@compute @workgroup_size(WG_1D)
fn scatter_cas(@builtin(global_invocation_id) gid: vec3<u32>, @builtin(num_workgroups) nwg: vec3<u32>) {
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
        let v = w * feat[ch * p.s + src];
        let o = ch * p.cells + u32(target_cell);
        var old = atomicLoad(&out_bits[o]);
        loop {
            let r = atomicCompareExchangeWeak(&out_bits[o], old, bitcast<u32>(bitcast<f32>(old) + v));
            if r.exchanged {
                break;
            }
            old = r.old_value;
        }
    }
}

// Intervals: (first index into `order`, length, cell) per interval; `order`
// holds (point, point % s) per point.
@group(0) @binding(5) var<storage, read> order: array<vec2<u32>>;
@group(0) @binding(6) var<storage, read> intervals: array<vec4<u32>>;
@group(0) @binding(7) var<storage, read_write> out: array<f32>;

// One invocation per (interval: gid.x, channel: gid.y).
@compute @workgroup_size(WG_1D)
fn segment_sum(@builtin(global_invocation_id) gid: vec3<u32>) {
    let k = gid.x;
    if k >= p.intervals {
        return;
    }
    let ch = gid.y;
    let iv = intervals[k];
    let row = ch * p.s;
    var acc = 0.0;
    for (var j = 0u; j < iv.y; j++) {
        let pt = order[iv.x + j];
        acc = fma(weight[pt.x], feat[row + pt.y], acc);
    }
    out[ch * p.cells + iv.z] = acc;
}
