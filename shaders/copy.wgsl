// Strided copy of up to 6 dimensions: out[o_off + Σ c·o_stride] =
// x[x_off + Σ c·x_stride] for every coordinate c of `shape`. With the right
// strides and offsets this is permute, slice, concat (writing into an offset
// of a larger tensor) and patchify / un-patchify.

// Params (group 0, binding 0) is generated from the Rust `Params` of src/ops/copy.rs.

@group(0) @binding(0) var<uniform> p: Params;
@group(0) @binding(1) var<storage, read> x: array<f32>;
@group(0) @binding(2) var<storage, read_write> out: array<f32>;

@compute @workgroup_size(WG_1D)
fn main(@builtin(global_invocation_id) gid: vec3<u32>, @builtin(num_workgroups) nwg: vec3<u32>) {
    let i = linear_index(gid, nwg);
    if i >= p.total {
        return;
    }
    var rem = i;
    var xi = p.x_off;
    var oi = p.o_off;
    // Innermost dimension is 5; peel coordinates from the flat index over
    // the dimensions in use.
    for (var d = 5; d >= 6 - i32(p.ndims); d--) {
        let du = u32(d);
        let size = p.shape[du / 4u][du % 4u];
        let c = rem % size;
        rem = rem / size;
        xi += c * p.x_stride[du / 4u][du % 4u];
        oi += c * p.o_stride[du / 4u][du % 4u];
    }
    out[oi] = x[xi];
}
