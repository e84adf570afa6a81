// The patches of a convolution whose kernel is no wider than its stride and
// has no padding (SECONDFPN's kernel = stride, strided 1×1), gathered for k1
// as [n, cin·kh·kw, p]: feature (ci·kh + ky)·kw + kx, pixel oy·ow + ox
// (`main`); and the inverse for a transposed convolution of kernel = stride,
// whose matrix product gives [cout·kh·kw, h·w] (`shuffle`). See
// src/ops/patches.rs.
//
// One invocation per four output pixels of one output row of one plane: for
// each kernel row, PS vec4s of input give PK vec4s of output, a transpose in
// registers. A CPU driver loads and stores lane by lane, a vec4 at not much
// more than the cost of one element, so this is 4·PK scalar accesses fewer
// per kernel row than a strided copy.

// Horizontal stride (2 or 4) and kernel width (1 to PS).
override PS: u32 = 4u;
override PK: u32 = 4u;

// Params (group 0, binding 0) is generated from the Rust `Params` of src/ops/patches.rs.

@group(0) @binding(0) var<uniform> p: Params;
@group(0) @binding(1) var<storage, read> x4: array<vec4<f32>>;
@group(0) @binding(2) var<storage, read_write> out4: array<vec4<f32>>;

// Element e of the row segment v (e a constant once the loops unroll).
fn pick(v: array<vec4<f32>, 4>, e: u32) -> f32 {
    return v[e / 4u][e % 4u];
}

@compute @workgroup_size(WG_ROW)
fn main(@builtin(global_invocation_id) gid: vec3<u32>) {
    let q = gid.x;
    let oy = gid.y;
    let ow4 = p.ow / 4u;
    if q >= ow4 {
        return;
    }
    let plane = p.plane0 + gid.z;
    let w4 = p.w / 4u;
    for (var ky = 0u; ky < p.kh; ky++) {
        // Input columns 4q·PS .. 4q·PS + 4·PS - 1 of row oy·sh + ky.
        let row = p.x_off + (plane * p.h + oy * p.sh + ky) * w4 + q * PS;
        var v: array<vec4<f32>, 4>;
        for (var j = 0u; j < PS; j++) {
            v[j] = x4[row + j];
        }
        let f0 = (plane * p.kh + ky) * PK;
        for (var kx = 0u; kx < PK; kx++) {
            let o = vec4(pick(v, kx), pick(v, PS + kx), pick(v, 2u * PS + kx), pick(v, 3u * PS + kx));
            out4[p.o_off + (f0 + kx) * (p.p / 4u) + oy * ow4 + q] = o;
        }
    }
}

// `shuffle`: out[co, iy·kh + ky, ix·PK + kx] = cols[(co·kh + ky)·PK + kx,
// iy·w + ix] (PS = PK, the stride); x4 holds cols, out4 the image
// [cout, h·kh, w·PK]. One invocation per four input pixels of one row of
// one channel: PK vec4s in, PK vec4s out per kernel row.
@compute @workgroup_size(WG_ROW)
fn shuffle(@builtin(global_invocation_id) gid: vec3<u32>) {
    let q = gid.x;
    let iy = gid.y;
    let w4 = p.w / 4u;
    if q >= w4 {
        return;
    }
    let co = p.plane0 + gid.z;
    let hw4 = p.h * w4;
    let ow4 = p.ow / 4u;
    for (var ky = 0u; ky < p.kh; ky++) {
        var v: array<vec4<f32>, 4>;
        for (var kx = 0u; kx < PK; kx++) {
            v[kx] = x4[p.x_off + ((co * p.kh + ky) * PK + kx) * hw4 + iy * w4 + q];
        }
        // Output element i·PK + kx of the row segment is pixel i's tap kx.
        let row = p.o_off + (co * p.oh + iy * p.kh + ky) * ow4 + q * PK;
        for (var m = 0u; m < PK; m++) {
            let e = 4u * m;
            out4[row + m] = vec4(v[e % PK][e / PK], v[(e + 1u) % PK][(e + 1u) / PK], v[(e + 2u) % PK][(e + 2u) / PK], v[(e + 3u) % PK][(e + 3u) / PK]);
        }
    }
}
