// Shared by the kernels that read an NCHW input as texels (conv_bcast.wgsl,
// winograd.wgsl): each declares the input's read-only storage image `xt`
// (recorder::Binding::Texels) and Params with the input's h and w. A lane's
// row segment of consecutive inputs is the texels that hold it and one
// shift, picked with selects, where a storage-buffer load at a per-lane
// address costs a bounds-checked branch per lane for each value.

// Texel i of the input (TEXEL_ROW to a row). A negative i (padding before the
// first row) reads as zero; no value it gives is used.
fn x_texel(i: i32) -> vec4<f32> {
    return textureLoad(xt, vec2<i32>(i & 4095, i >> 12u));
}

// Value s (0-3) of v0..v3, without a branch or an indexed array.
fn pick(v0: f32, v1: f32, v2: f32, v3: f32, s: i32) -> f32 {
    return select(select(v0, v1, s == 1), select(v2, v3, s == 3), s >= 2);
}

// v where the row is inside and column ix too, else zero (padding).
fn keep(v: f32, row_ok: bool, ix: i32) -> f32 {
    return select(0.0, v, row_ok && ix >= 0 && ix < i32(p.w));
}

// Element of column 0 of row iy (clamped into the image) of the plane from
// element base.
fn row_start(base: u32, iy: i32) -> i32 {
    return i32(base) + clamp(iy, 0, i32(p.h) - 1) * i32(p.w);
}

// segN: inputs ix0 .. ix0 + N - 1 of row iy of the plane from element base,
// zero outside the image: the texels that hold them and one shift, the same
// for all N. Written out: arrays that loops index stay in memory.
fn seg6(base: u32, iy: i32, ix0: i32) -> array<f32, 6> {
    let row_ok = iy >= 0 && iy < i32(p.h);
    let e = row_start(base, iy) + ix0;
    let q = e >> 2u;
    let sh = e & 3;
    let t0 = x_texel(q);
    let t1 = x_texel(q + 1);
    let t2 = x_texel(q + 2);
    return array<f32, 6>(
        keep(pick(t0.x, t0.y, t0.z, t0.w, sh), row_ok, ix0 + 0),
        keep(pick(t0.y, t0.z, t0.w, t1.x, sh), row_ok, ix0 + 1),
        keep(pick(t0.z, t0.w, t1.x, t1.y, sh), row_ok, ix0 + 2),
        keep(pick(t0.w, t1.x, t1.y, t1.z, sh), row_ok, ix0 + 3),
        keep(pick(t1.x, t1.y, t1.z, t1.w, sh), row_ok, ix0 + 4),
        keep(pick(t1.y, t1.z, t1.w, t2.x, sh), row_ok, ix0 + 5),
    );
}

fn seg9(base: u32, iy: i32, ix0: i32) -> array<f32, 9> {
    let row_ok = iy >= 0 && iy < i32(p.h);
    let e = row_start(base, iy) + ix0;
    let q = e >> 2u;
    let sh = e & 3;
    let t0 = x_texel(q);
    let t1 = x_texel(q + 1);
    let t2 = x_texel(q + 2);
    return array<f32, 9>(
        keep(pick(t0.x, t0.y, t0.z, t0.w, sh), row_ok, ix0 + 0),
        keep(pick(t0.y, t0.z, t0.w, t1.x, sh), row_ok, ix0 + 1),
        keep(pick(t0.z, t0.w, t1.x, t1.y, sh), row_ok, ix0 + 2),
        keep(pick(t0.w, t1.x, t1.y, t1.z, sh), row_ok, ix0 + 3),
        keep(pick(t1.x, t1.y, t1.z, t1.w, sh), row_ok, ix0 + 4),
        keep(pick(t1.y, t1.z, t1.w, t2.x, sh), row_ok, ix0 + 5),
        keep(pick(t1.z, t1.w, t2.x, t2.y, sh), row_ok, ix0 + 6),
        keep(pick(t1.w, t2.x, t2.y, t2.z, sh), row_ok, ix0 + 7),
        keep(pick(t2.x, t2.y, t2.z, t2.w, sh), row_ok, ix0 + 8),
    );
}

fn seg10(base: u32, iy: i32, ix0: i32) -> array<f32, 10> {
    let row_ok = iy >= 0 && iy < i32(p.h);
    let e = row_start(base, iy) + ix0;
    let q = e >> 2u;
    let sh = e & 3;
    let t0 = x_texel(q);
    let t1 = x_texel(q + 1);
    let t2 = x_texel(q + 2);
    let t3 = x_texel(q + 3);
    return array<f32, 10>(
        keep(pick(t0.x, t0.y, t0.z, t0.w, sh), row_ok, ix0 + 0),
        keep(pick(t0.y, t0.z, t0.w, t1.x, sh), row_ok, ix0 + 1),
        keep(pick(t0.z, t0.w, t1.x, t1.y, sh), row_ok, ix0 + 2),
        keep(pick(t0.w, t1.x, t1.y, t1.z, sh), row_ok, ix0 + 3),
        keep(pick(t1.x, t1.y, t1.z, t1.w, sh), row_ok, ix0 + 4),
        keep(pick(t1.y, t1.z, t1.w, t2.x, sh), row_ok, ix0 + 5),
        keep(pick(t1.z, t1.w, t2.x, t2.y, sh), row_ok, ix0 + 6),
        keep(pick(t1.w, t2.x, t2.y, t2.z, sh), row_ok, ix0 + 7),
        keep(pick(t2.x, t2.y, t2.z, t2.w, sh), row_ok, ix0 + 8),
        keep(pick(t2.y, t2.z, t2.w, t3.x, sh), row_ok, ix0 + 9),
    );
}

fn seg18(base: u32, iy: i32, ix0: i32) -> array<f32, 18> {
    let row_ok = iy >= 0 && iy < i32(p.h);
    let e = row_start(base, iy) + ix0;
    let q = e >> 2u;
    let sh = e & 3;
    let t0 = x_texel(q);
    let t1 = x_texel(q + 1);
    let t2 = x_texel(q + 2);
    let t3 = x_texel(q + 3);
    let t4 = x_texel(q + 4);
    let t5 = x_texel(q + 5);
    return array<f32, 18>(
        keep(pick(t0.x, t0.y, t0.z, t0.w, sh), row_ok, ix0 + 0),
        keep(pick(t0.y, t0.z, t0.w, t1.x, sh), row_ok, ix0 + 1),
        keep(pick(t0.z, t0.w, t1.x, t1.y, sh), row_ok, ix0 + 2),
        keep(pick(t0.w, t1.x, t1.y, t1.z, sh), row_ok, ix0 + 3),
        keep(pick(t1.x, t1.y, t1.z, t1.w, sh), row_ok, ix0 + 4),
        keep(pick(t1.y, t1.z, t1.w, t2.x, sh), row_ok, ix0 + 5),
        keep(pick(t1.z, t1.w, t2.x, t2.y, sh), row_ok, ix0 + 6),
        keep(pick(t1.w, t2.x, t2.y, t2.z, sh), row_ok, ix0 + 7),
        keep(pick(t2.x, t2.y, t2.z, t2.w, sh), row_ok, ix0 + 8),
        keep(pick(t2.y, t2.z, t2.w, t3.x, sh), row_ok, ix0 + 9),
        keep(pick(t2.z, t2.w, t3.x, t3.y, sh), row_ok, ix0 + 10),
        keep(pick(t2.w, t3.x, t3.y, t3.z, sh), row_ok, ix0 + 11),
        keep(pick(t3.x, t3.y, t3.z, t3.w, sh), row_ok, ix0 + 12),
        keep(pick(t3.y, t3.z, t3.w, t4.x, sh), row_ok, ix0 + 13),
        keep(pick(t3.z, t3.w, t4.x, t4.y, sh), row_ok, ix0 + 14),
        keep(pick(t3.w, t4.x, t4.y, t4.z, sh), row_ok, ix0 + 15),
        keep(pick(t4.x, t4.y, t4.z, t4.w, sh), row_ok, ix0 + 16),
        keep(pick(t4.y, t4.z, t4.w, t5.x, sh), row_ok, ix0 + 17),
    );
}

fn seg22(base: u32, iy: i32, ix0: i32) -> array<f32, 22> {
    let row_ok = iy >= 0 && iy < i32(p.h);
    let e = row_start(base, iy) + ix0;
    let q = e >> 2u;
    let sh = e & 3;
    let t0 = x_texel(q);
    let t1 = x_texel(q + 1);
    let t2 = x_texel(q + 2);
    let t3 = x_texel(q + 3);
    let t4 = x_texel(q + 4);
    let t5 = x_texel(q + 5);
    let t6 = x_texel(q + 6);
    return array<f32, 22>(
        keep(pick(t0.x, t0.y, t0.z, t0.w, sh), row_ok, ix0 + 0),
        keep(pick(t0.y, t0.z, t0.w, t1.x, sh), row_ok, ix0 + 1),
        keep(pick(t0.z, t0.w, t1.x, t1.y, sh), row_ok, ix0 + 2),
        keep(pick(t0.w, t1.x, t1.y, t1.z, sh), row_ok, ix0 + 3),
        keep(pick(t1.x, t1.y, t1.z, t1.w, sh), row_ok, ix0 + 4),
        keep(pick(t1.y, t1.z, t1.w, t2.x, sh), row_ok, ix0 + 5),
        keep(pick(t1.z, t1.w, t2.x, t2.y, sh), row_ok, ix0 + 6),
        keep(pick(t1.w, t2.x, t2.y, t2.z, sh), row_ok, ix0 + 7),
        keep(pick(t2.x, t2.y, t2.z, t2.w, sh), row_ok, ix0 + 8),
        keep(pick(t2.y, t2.z, t2.w, t3.x, sh), row_ok, ix0 + 9),
        keep(pick(t2.z, t2.w, t3.x, t3.y, sh), row_ok, ix0 + 10),
        keep(pick(t2.w, t3.x, t3.y, t3.z, sh), row_ok, ix0 + 11),
        keep(pick(t3.x, t3.y, t3.z, t3.w, sh), row_ok, ix0 + 12),
        keep(pick(t3.y, t3.z, t3.w, t4.x, sh), row_ok, ix0 + 13),
        keep(pick(t3.z, t3.w, t4.x, t4.y, sh), row_ok, ix0 + 14),
        keep(pick(t3.w, t4.x, t4.y, t4.z, sh), row_ok, ix0 + 15),
        keep(pick(t4.x, t4.y, t4.z, t4.w, sh), row_ok, ix0 + 16),
        keep(pick(t4.y, t4.z, t4.w, t5.x, sh), row_ok, ix0 + 17),
        keep(pick(t4.z, t4.w, t5.x, t5.y, sh), row_ok, ix0 + 18),
        keep(pick(t4.w, t5.x, t5.y, t5.z, sh), row_ok, ix0 + 19),
        keep(pick(t5.x, t5.y, t5.z, t5.w, sh), row_ok, ix0 + 20),
        keep(pick(t5.y, t5.z, t5.w, t6.x, sh), row_ok, ix0 + 21),
    );
}
