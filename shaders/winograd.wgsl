// Winograd convolution, 3×3 at stride 1 (src/ops/winograd.rs): the input and
// output transforms around one batched matrix product per tile position.
//
// F(4×4, 3×3) at the points 0, 1, −1, 2, −1/2: 6×6 input tiles, 36 products.
//
// For a band of tile rows, `input` writes V[ξ][ci][t] = (Bᵀ d B)[ξ] of the
// tile t's input patch d; the matrix product gives M[ξ][co][t] =
// Σ_ci U[ξ][co][ci] · V[ξ][ci][t] with U = G g Gᵀ (transformed on the host);
// `output` writes Aᵀ M A plus the epilogue (bias, residual, activation,
// the order of conv2d) for M's rows c0..c0 + c (convolutions that share
// their input share V and the product, and take their rows of M). Columns
// from band_tiles to cols (the product takes whole vec4s of them) are zero
// in V and never read from M.
//
// The grid is the band itself (x: tile columns, y: tile rows, z: channels),
// so no invocation divides its index (CPU drivers divide one lane at a time).

// Params (group 0, binding 0) is generated from the Rust `Params` of src/ops/winograd.rs.

@group(0) @binding(0) var<uniform> p: Params;
@group(0) @binding(1) var<storage, read> src: array<f32>;
@group(0) @binding(2) var<storage, read> bias: array<f32>;
// The residual and the destination in vec4s: the output transform stores a
// tile's row of four pixels as one where the rows allow (ROW4). A CPU driver
// stores lane by lane and checks every component against the binding, but a
// vec4 takes one branch per lane and one address where four single stores
// take four. Single elements are components (`dst[e >> 2u][e & 3u]`).
@group(0) @binding(3) var<storage, read> res: array<vec4<f32>>;
@group(0) @binding(4) var<storage, read_write> dst: array<vec4<f32>>;
// The input transform's input, as texels (recorder::Binding::Texels): a
// patch row is three texels and a shift for all lanes, where each per-lane
// storage-buffer load is a bounds-checked branch per lane.
@group(0) @binding(5) var xt: texture_storage_2d<rgba32float, read>;

const EPI_BIAS: u32 = 8u;
const EPI_RES: u32 = 16u;
// p.flags bit (ROW4 in winograd.rs): the output's rows, its first element and
// the residual's are whole vec4s (a width and offsets that are multiples of 4).
const ROW4: u32 = 4096u;

// Bᵀ·v of F(4×4, 3×3).
fn bt6(v: array<f32, 6>) -> array<f32, 6> {
    return array<f32, 6>(
        v[0] + 1.5 * v[1] - 2.0 * v[2] - 1.5 * v[3] + v[4],
        -v[1] - 2.5 * v[2] - 0.5 * v[3] + v[4],
        v[1] + 0.5 * v[2] - 2.5 * v[3] + v[4],
        -0.5 * v[1] - v[2] + 0.5 * v[3] + v[4],
        2.0 * v[1] - v[2] - 2.0 * v[3] + v[4],
        v[1] + 1.5 * v[2] - 2.0 * v[3] - 1.5 * v[4] + v[5],
    );
}

// Aᵀ·m of F(4×4, 3×3).
fn at6(m: array<f32, 6>) -> array<f32, 4> {
    let s = m[1] + m[2];
    let d = m[1] - m[2];
    return array<f32, 4>(
        m[0] + s + (m[3] + m[4]),
        d + 2.0 * m[3] - 0.5 * m[4],
        s + 4.0 * m[3] + 0.25 * m[4],
        d + 8.0 * m[3] - 0.125 * m[4] + m[5],
    );
}

// Row iy of the patch of plane `plane` from column ix0: six inputs, zero
// outside the image (texel_rows.wgsl).
fn patch_row(plane: u32, iy: i32, ix0: i32) -> array<f32, 6> {
    return seg6(p.src_off + plane * p.h * p.w, iy, ix0);
}

// Zeroes the columns past the band's tiles (the first invocation of each
// channel; at most three columns).
fn zero_padding(c: u32) {
    for (var t = p.band_tiles; t < p.cols; t++) {
        for (var k = 0u; k < 36u; k++) {
            let e = (k * p.c + c) * p.cols + t;
            dst[e >> 2u][e & 3u] = 0.0;
        }
    }
}

@compute @workgroup_size(8)
fn input(@builtin(global_invocation_id) gid: vec3<u32>) {
    let tx = gid.x;
    let r = gid.y;
    let c = gid.z;
    if tx == 0u && r == 0u {
        zero_padding(c);
    }
    if tx >= p.tiles_w {
        return;
    }
    let iy0 = i32((p.ty0 + r) * 4u) - i32(p.ph);
    let ix0 = i32(tx * 4u) - i32(p.pw);
    let d0 = patch_row(c, iy0, ix0);
    let d1 = patch_row(c, iy0 + 1, ix0);
    let d2 = patch_row(c, iy0 + 2, ix0);
    let d3 = patch_row(c, iy0 + 3, ix0);
    let d4 = patch_row(c, iy0 + 4, ix0);
    let d5 = patch_row(c, iy0 + 5, ix0);
    // Bᵀ over each column of the 6×6 patch, then over each row of that.
    var t: array<array<f32, 6>, 6>;
    for (var j = 0; j < 6; j++) {
        let b = bt6(array<f32, 6>(d0[j], d1[j], d2[j], d3[j], d4[j], d5[j]));
        for (var i = 0; i < 6; i++) {
            t[i][j] = b[i];
        }
    }
    let col_t = r * p.tiles_w + tx;
    for (var i = 0u; i < 6u; i++) {
        let v = bt6(t[i]);
        for (var j = 0u; j < 6u; j++) {
            let e = ((i * 6u + j) * p.c + c) * p.cols + col_t;
            dst[e >> 2u][e & 3u] = v[j];
        }
    }
}

// act(y + bias + res) stored at output pixel (oy, ox) of channel c, if inside.
fn store_out(c: u32, oy: u32, ox: u32, y: f32, b: f32) {
    if oy >= p.oh || ox >= p.ow {
        return;
    }
    let i = (c * p.oh + oy) * p.ow + ox;
    var v = y + b;
    if (p.flags & EPI_RES) != 0u {
        let e = p.res_off + i;
        v += res[e >> 2u][e & 3u];
    }
    let e = p.dst_off + i;
    dst[e >> 2u][e & 3u] = activate_by(v, (p.flags >> 8u) & 3u);
}

// store_out for the four pixels of a tile's row from column ox (ROW4: all
// inside the image once the row is).
fn store_row4(c: u32, oy: u32, ox: u32, y: array<f32, 4>, b: f32) {
    if oy >= p.oh {
        return;
    }
    let i = (c * p.oh + oy) * p.ow + ox;
    var v = vec4<f32>(y[0], y[1], y[2], y[3]) + b;
    if (p.flags & EPI_RES) != 0u {
        v += res[(p.res_off + i) >> 2u];
    }
    dst[(p.dst_off + i) >> 2u] = activate4_by(v, (p.flags >> 8u) & 3u);
}

fn bias_of(c: u32) -> f32 {
    return select(0.0, bias[c], (p.flags & EPI_BIAS) != 0u);
}

@compute @workgroup_size(8)
fn output(@builtin(global_invocation_id) gid: vec3<u32>) {
    let tx = gid.x;
    let r = gid.y;
    let c = gid.z;
    if tx >= p.tiles_w {
        return;
    }
    let col_t = r * p.tiles_w + tx;
    // Aᵀ over each column of M's 6×6 tile, then over each row of that.
    var t: array<array<f32, 6>, 4>;
    for (var j = 0u; j < 6u; j++) {
        var col: array<f32, 6>;
        for (var i = 0u; i < 6u; i++) {
            col[i] = src[((i * 6u + j) * p.m_rows + p.c0 + c) * p.cols + col_t];
        }
        let a = at6(col);
        for (var i = 0u; i < 4u; i++) {
            t[i][j] = a[i];
        }
    }
    let b = bias_of(c);
    let oy0 = (p.ty0 + r) * 4u;
    let row4 = (p.flags & ROW4) != 0u;
    for (var i = 0u; i < 4u; i++) {
        let y = at6(t[i]);
        if row4 {
            store_row4(c, oy0 + i, tx * 4u, y, b);
        } else {
            for (var j = 0u; j < 4u; j++) {
                store_out(c, oy0 + i, tx * 4u + j, y[j], b);
            }
        }
    }
}
