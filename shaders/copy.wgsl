// Strided copy of up to 6 dimensions: out[o_off + Σ c·o_stride] =
// x[x_off + Σ c·x_stride] for every coordinate c of `shape`. With the right
// strides and offsets this is permute, slice, concat (writing into an offset
// of a larger tensor) and patchify / un-patchify.

// Params (group 0, binding 0) is generated from the Rust `Params` of src/ops/copy.rs.

@group(0) @binding(0) var<uniform> p: Params;
@group(0) @binding(1) var<storage, read> x: array<f32>;
@group(0) @binding(2) var<storage, read_write> out: array<f32>;
// `main4`'s view of the same bindings: runs of four elements, where the
// innermost dimension is contiguous on both sides and everything else is in
// whole vec4s (sizes, strides and offsets in vec4s).
@group(0) @binding(1) var<storage, read> x4: array<vec4<f32>>;
@group(0) @binding(2) var<storage, read_write> out4: array<vec4<f32>>;

// Copies of more than 2^24 elements divide as integers (a variant: on CPU
// drivers an integer division is scalar and slow, and a branch between the
// two would run both).
override INT_DIV: bool = false;

// Takes the coordinate of one dimension (size, 1 / size, strides) off the
// flat index `rem`, adding it to the two element offsets.
fn peel(rem: ptr<function, u32>, xi: ptr<function, u32>, oi: ptr<function, u32>, size: u32, inv: f32, xs: u32, os: u32) {
    var q: u32;
    if INT_DIV {
        q = *rem / size;
    } else {
        q = div_small(*rem, size, inv);
    }
    let c = *rem - q * size;
    *rem = q;
    *xi += c * xs;
    *oi += c * os;
}

// The source and destination offsets of flat index i.
fn offsets(i: u32) -> vec2<u32> {
    var rem = i;
    var xi = p.x_off;
    var oi = p.o_off;
    // Innermost dimension first, only the `ndims` in use. Written out rather
    // than looped: constant indices into the parameters are plain loads, and
    // a branch no lane takes is skipped.
    peel(&rem, &xi, &oi, p.shape[1].y, p.inv[1].y, p.x_stride[1].y, p.o_stride[1].y);
    if p.ndims > 1u {
        peel(&rem, &xi, &oi, p.shape[1].x, p.inv[1].x, p.x_stride[1].x, p.o_stride[1].x);
    }
    if p.ndims > 2u {
        peel(&rem, &xi, &oi, p.shape[0].w, p.inv[0].w, p.x_stride[0].w, p.o_stride[0].w);
    }
    if p.ndims > 3u {
        peel(&rem, &xi, &oi, p.shape[0].z, p.inv[0].z, p.x_stride[0].z, p.o_stride[0].z);
    }
    if p.ndims > 4u {
        peel(&rem, &xi, &oi, p.shape[0].y, p.inv[0].y, p.x_stride[0].y, p.o_stride[0].y);
    }
    if p.ndims > 5u {
        peel(&rem, &xi, &oi, p.shape[0].x, p.inv[0].x, p.x_stride[0].x, p.o_stride[0].x);
    }
    return vec2<u32>(xi, oi);
}

@compute @workgroup_size(WG_1D)
fn main(@builtin(global_invocation_id) gid: vec3<u32>, @builtin(num_workgroups) nwg: vec3<u32>) {
    let i = linear_index(gid, nwg);
    if i >= p.total {
        return;
    }
    let o = offsets(i);
    out[o.y] = x[o.x];
}

@compute @workgroup_size(WG_1D)
fn main4(@builtin(global_invocation_id) gid: vec3<u32>, @builtin(num_workgroups) nwg: vec3<u32>) {
    let i = linear_index(gid, nwg);
    if i >= p.total {
        return;
    }
    let o = offsets(i);
    out4[o.y] = x4[o.x];
}
