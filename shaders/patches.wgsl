// The patches of a convolution whose kernel is no wider than its stride and
// has no padding (SECONDFPN's kernel = stride, strided 1×1), gathered for k1
// as [n, cin·kh·kw, p]: feature (ci·kh + ky)·kw + kx, pixel oy·ow + ox
// (`main`); and the inverse for a transposed convolution of kernel = stride,
// whose matrix product gives [cout·kh·kw, h·w] (`shuffle`). See
// src/ops/patches.rs.
//
// One invocation per four pixels of one row of one plane: for each kernel
// row, s vec4s of input give k vec4s of output (horizontal stride s, kernel
// width k), a transpose in registers. A CPU driver loads and stores lane by
// lane, a vec4 at not much more than the cost of one element, so this is
// 4·k scalar accesses fewer per kernel row than a strided copy.
//
// (s, k) is a parameter, and each supported pair a case written out with
// constants (so its loops unroll): one pipeline serves them all, where a
// variant each would cost a fresh machine a compilation each.

// Params (group 0, binding 0) is generated from the Rust `Params` of src/ops/patches.rs.

@group(0) @binding(0) var<uniform> p: Params;
@group(0) @binding(1) var<storage, read> x4: array<vec4<f32>>;
@group(0) @binding(2) var<storage, read_write> out4: array<vec4<f32>>;

// Element e of the row segment v (e a constant once the loops unroll).
fn pick(v: array<vec4<f32>, 4>, e: u32) -> f32 {
    return v[e / 4u][e % 4u];
}

// `main` for one kernel row: input columns 4q·s .. 4q·s + 4s - 1 from vec4
// `row` on, features f0 .. f0 + k - 1 at pixel vec4 `px`.
fn gather_row(s: u32, k: u32, row: u32, f0: u32, px: u32) {
    var v: array<vec4<f32>, 4>;
    for (var j = 0u; j < s; j++) {
        v[j] = x4[row + j];
    }
    for (var kx = 0u; kx < k; kx++) {
        out4[(f0 + kx) * (p.p / 4u) + px] = vec4(pick(v, kx), pick(v, s + kx), pick(v, 2u * s + kx), pick(v, 3u * s + kx));
    }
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
        let row = (plane * p.h + oy * p.sh + ky) * w4 + q * p.s;
        let f0 = (plane * p.kh + ky) * p.k;
        let px = oy * ow4 + q;
        // A uniform branch: only the taken case runs.
        switch p.s * 8u + p.k {
            case 17u: { gather_row(2u, 1u, row, f0, px); }
            case 18u: { gather_row(2u, 2u, row, f0, px); }
            case 33u: { gather_row(4u, 1u, row, f0, px); }
            case 36u: { gather_row(4u, 4u, row, f0, px); }
            default: {}
        }
    }
}

// `shuffle` for one kernel row, kernel width k = s: k vec4s in (taps kx of
// four input pixels from vec4 `col` on, `stride` vec4s apart), k vec4s out
// from vec4 `row` on; output element i·k + kx is pixel i's tap kx.
fn shuffle_row(k: u32, col: u32, stride: u32, row: u32) {
    var v: array<vec4<f32>, 4>;
    for (var kx = 0u; kx < k; kx++) {
        v[kx] = x4[col + kx * stride];
    }
    for (var m = 0u; m < k; m++) {
        let e = 4u * m;
        out4[row + m] = vec4(v[e % k][e / k], v[(e + 1u) % k][(e + 1u) / k], v[(e + 2u) % k][(e + 2u) / k], v[(e + 3u) % k][(e + 3u) / k]);
    }
}

// `shuffle`: out[co, iy·kh + ky, ix·k + kx] = cols[(co·kh + ky)·k + kx,
// iy·w + ix] (s = k); x4 holds cols, out4 the image [cout, h·kh, w·k].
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
        let col = (co * p.kh + ky) * p.k * hw4 + iy * w4 + q;
        let row = (co * p.oh + iy * p.kh + ky) * ow4 + q * p.k;
        switch p.k {
            case 2u: { shuffle_row(2u, col, hw4, row); }
            case 4u: { shuffle_row(4u, col, hw4, row); }
            default: {}
        }
    }
}
