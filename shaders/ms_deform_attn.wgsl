// Multi-scale deformable attention sampling (Deformable-DETR semantics): for
// every query q and head m, the output channel d is
//   Σ_l Σ_p  A[q, m, l, p] · bilinear(V_l[:, m, d], loc[q, m, l, p])
// with locations normalised to [0, 1], pixel coordinate = loc·size − 0.5
// (align_corners = False) and zero outside the level. One invocation per
// (sample, query, head, channel).

// Params (group 0, binding 0) is generated from the Rust `Params` of src/ops/ms_deform_attn.rs.

@group(0) @binding(0) var<uniform> p: Params;
// [n, rows, heads, dim]
@group(0) @binding(1) var<storage, read> value: array<f32>;
// [n, nq, heads, nlevels, points, 2] as (x, y)
@group(0) @binding(2) var<storage, read> loc: array<f32>;
// [n, nq, heads, nlevels, points]
@group(0) @binding(3) var<storage, read> attn: array<f32>;
// [n, nq, heads, dim]
@group(0) @binding(4) var<storage, read_write> out: array<f32>;

fn corner(base: u32, start: u32, h: u32, w: u32, y: i32, x: i32) -> f32 {
    let inside = y >= 0 && y < i32(h) && x >= 0 && x < i32(w);
    let r = start + u32(clamp(y, 0, i32(h) - 1)) * w + u32(clamp(x, 0, i32(w) - 1));
    return select(0.0, value[base + r * p.heads * p.dim], inside);
}

@compute @workgroup_size(WG_1D)
fn main(@builtin(global_invocation_id) gid: vec3<u32>, @builtin(num_workgroups) nwg: vec3<u32>) {
    let i = linear_index(gid, nwg);
    if i >= p.total {
        return;
    }
    // (n, q, m, d) from i: in float arithmetic below 2^24 (a uniform branch;
    // CPU drivers divide integers one lane at a time).
    var d: u32;
    var m: u32;
    var q: u32;
    var n: u32;
    if p.small != 0u {
        let a = div_small(i, p.dim, p.inv_dim);
        let b = div_small(a, p.heads, p.inv_heads);
        n = div_small(b, p.nq, p.inv_nq);
        d = i - a * p.dim;
        m = a - b * p.heads;
        q = b - n * p.nq;
    } else {
        d = i % p.dim;
        m = (i / p.dim) % p.heads;
        q = (i / (p.dim * p.heads)) % p.nq;
        n = i / (p.dim * p.heads * p.nq);
    }
    let vbase = n * p.rows * p.heads * p.dim + m * p.dim + d;
    let abase = ((n * p.nq + q) * p.heads + m) * p.nlevels * p.points;
    var acc = 0.0;
    for (var l = 0u; l < p.nlevels; l++) {
        let lv = p.levels[l];
        let h = lv.x;
        let w = lv.y;
        for (var s = 0u; s < p.points; s++) {
            let a = abase + l * p.points + s;
            let x = loc[2u * a] * f32(w) - 0.5;
            let y = loc[2u * a + 1u] * f32(h) - 0.5;
            let x0 = floor(x);
            let y0 = floor(y);
            let lx = x - x0;
            let ly = y - y0;
            let ix = i32(x0);
            let iy = i32(y0);
            let v = (1.0 - ly) * (1.0 - lx) * corner(vbase, lv.z, h, w, iy, ix)
                + (1.0 - ly) * lx * corner(vbase, lv.z, h, w, iy, ix + 1)
                + ly * (1.0 - lx) * corner(vbase, lv.z, h, w, iy + 1, ix)
                + ly * lx * corner(vbase, lv.z, h, w, iy + 1, ix + 1);
            acc = fma(attn[a], v, acc);
        }
    }
    out[i] = acc;
}
