// 2-D convolution for SIMD CPU drivers (lavapipe), NCHW, with fused bias,
// residual add and activation: out = act(conv(x, w) + bias + res).
//
// CPU drivers run a workgroup of 8 invocations as one 8-wide SIMD group and
// cannot tell a load that is the same for every lane from one that is not:
// every load costs eight. So each lane loads different data: the lane's own
// four output pixels of the input, and the weights of its own output
// channels, which subgroupBroadcast (a register shuffle) then hands to every
// lane. A workgroup covers 8·RL output channels by 8 tiles of 4 pixels (k3
// at stride 1 with RL > 1: 8 tiles of 8 pixels; k3 with RL = 1: 4 channels
// by 8 tiles of 8 pixels, see k3_row_fold); each loaded input value feeds
// 8·RL channels, each loaded weight 8 tiles. The weights arrive as texels
// of a read-only storage texture (recorder::Binding::Texels): a CPU driver
// loads a texel for all lanes with plain vector loads, where a vec4 storage
// load at a per-lane address takes a bounds-checked branch per lane and
// component. Weight loads are still the dearer ones (each is a call), so
// eight pixels per lane halve their cost per product. The input comes as
// texels too: a lane's row segment of consecutive inputs is the few texels
// that hold it and one shift (segN), where a storage-buffer load costs a
// bounds-checked branch per lane for each value; dilated rows take a texel
// per value.
//
//   k3: 3×3 kernels (2×2 ones too, their third tap zero), horizontal stride
//       1 (dilated rows: a lane takes every dilation-th pixel, so its row
//       segment still feeds all three taps) or 2 (undilated); any vertical
//       stride and dilation.
//   k7: 7×7 kernels (ResNet stems), horizontal stride 1 or 2, undilated; with
//       RL = 2, 8 tiles of 8 pixels (k7_row8).
//   k1: 1×1, stride 1, no padding, pixels in vec4s of the flattened image.
//
// Sums run over input channels, then kernel rows, then kernel columns, as in
// the reference (`conv2d_ref`). Weights come packed per block of 8·RL output
// channels (see `BcastWeights` in conv.rs).

// Groups of 8 output channels per workgroup: 1, 2 or 4.
override RL: u32 = 4u;
// Acc holds 8·GROUPS rows (bcast.wgsl): as many as RL takes.
const GROUPS: u32 = 4u;
// k3's and k7's horizontal stride: 1 or 2.
override SW: u32 = 1u;

// Params (group 0, binding 0) is generated from the Rust `Params` of
// src/ops/conv.rs; Acc, fma4 and the epilogue flags come from bcast.wgsl.

@group(0) @binding(0) var<uniform> p: Params;
// The input as texels (recorder::Binding::Texels; see texel_rows.wgsl).
@group(0) @binding(1) var xt: texture_storage_2d<rgba32float, read>;
@group(0) @binding(2) var ws: texture_storage_2d<rgba32float, read>;
@group(0) @binding(3) var<storage, read> bias: array<f32>;
@group(0) @binding(4) var<storage, read> res: array<f32>;
@group(0) @binding(5) var<storage, read_write> out: array<f32>;

// vec4 i of the packed weights (recorder::Binding::Texels, TEXEL_ROW to a row).
fn w_at(i: u32) -> vec4<f32> {
    return textureLoad(ws, vec2<u32>(i & 4095u, i >> 12u));
}

// One input (iy, ix), zero outside the image: a texel and its component.
fn x_one(base: u32, iy: i32, ix: i32) -> f32 {
    let e = row_start(base, iy) + ix;
    let t = x_texel(e >> 2u);
    return keep(pick(t.x, t.y, t.z, t.w, e & 3), iy >= 0 && iy < i32(p.h), ix);
}

// Ten inputs a dilation (pstep) apart from ix0: a segment when consecutive.
fn seg10_step(base: u32, iy: i32, ix0: i32, pstep: i32) -> array<f32, 10> {
    if pstep == 1 {
        return seg10(base, iy, ix0);
    }
    return array<f32, 10>(
        x_one(base, iy, ix0),
        x_one(base, iy, ix0 + pstep),
        x_one(base, iy, ix0 + 2 * pstep),
        x_one(base, iy, ix0 + 3 * pstep),
        x_one(base, iy, ix0 + 4 * pstep),
        x_one(base, iy, ix0 + 5 * pstep),
        x_one(base, iy, ix0 + 6 * pstep),
        x_one(base, iy, ix0 + 7 * pstep),
        x_one(base, iy, ix0 + 8 * pstep),
        x_one(base, iy, ix0 + 9 * pstep),
    );
}

// Channels c..c+7 (lane l's weights w) over three taps of one kernel row.
// The lane numbers must be constants: each line is one register shuffle.
fn fma3(acc: ptr<function, Acc>, c: u32, w: vec4<f32>, a0: vec4<f32>, a1: vec4<f32>, a2: vec4<f32>) {
    (*acc)[c] = fma(vec4(subgroupBroadcast(w.z, 0u)), a2, fma(vec4(subgroupBroadcast(w.y, 0u)), a1, fma(vec4(subgroupBroadcast(w.x, 0u)), a0, (*acc)[c])));
    (*acc)[c + 1u] = fma(vec4(subgroupBroadcast(w.z, 1u)), a2, fma(vec4(subgroupBroadcast(w.y, 1u)), a1, fma(vec4(subgroupBroadcast(w.x, 1u)), a0, (*acc)[c + 1u])));
    (*acc)[c + 2u] = fma(vec4(subgroupBroadcast(w.z, 2u)), a2, fma(vec4(subgroupBroadcast(w.y, 2u)), a1, fma(vec4(subgroupBroadcast(w.x, 2u)), a0, (*acc)[c + 2u])));
    (*acc)[c + 3u] = fma(vec4(subgroupBroadcast(w.z, 3u)), a2, fma(vec4(subgroupBroadcast(w.y, 3u)), a1, fma(vec4(subgroupBroadcast(w.x, 3u)), a0, (*acc)[c + 3u])));
    (*acc)[c + 4u] = fma(vec4(subgroupBroadcast(w.z, 4u)), a2, fma(vec4(subgroupBroadcast(w.y, 4u)), a1, fma(vec4(subgroupBroadcast(w.x, 4u)), a0, (*acc)[c + 4u])));
    (*acc)[c + 5u] = fma(vec4(subgroupBroadcast(w.z, 5u)), a2, fma(vec4(subgroupBroadcast(w.y, 5u)), a1, fma(vec4(subgroupBroadcast(w.x, 5u)), a0, (*acc)[c + 5u])));
    (*acc)[c + 6u] = fma(vec4(subgroupBroadcast(w.z, 6u)), a2, fma(vec4(subgroupBroadcast(w.y, 6u)), a1, fma(vec4(subgroupBroadcast(w.x, 6u)), a0, (*acc)[c + 6u])));
    (*acc)[c + 7u] = fma(vec4(subgroupBroadcast(w.z, 7u)), a2, fma(vec4(subgroupBroadcast(w.y, 7u)), a1, fma(vec4(subgroupBroadcast(w.x, 7u)), a0, (*acc)[c + 7u])));
}

// fma3 for a lane's eight pixels: a holds pixels 0-3's three taps, b pixels
// 4-7's; each broadcast weight serves both.
fn fma3x2(acc: ptr<function, Acc>, acc_b: ptr<function, Acc>, c: u32, w: vec4<f32>, a: array<vec4<f32>, 3>, b: array<vec4<f32>, 3>) {
    let x0 = vec4(subgroupBroadcast(w.x, 0u));
    let y0 = vec4(subgroupBroadcast(w.y, 0u));
    let z0 = vec4(subgroupBroadcast(w.z, 0u));
    (*acc)[c] = fma(z0, a[2], fma(y0, a[1], fma(x0, a[0], (*acc)[c])));
    (*acc_b)[c] = fma(z0, b[2], fma(y0, b[1], fma(x0, b[0], (*acc_b)[c])));
    let x1 = vec4(subgroupBroadcast(w.x, 1u));
    let y1 = vec4(subgroupBroadcast(w.y, 1u));
    let z1 = vec4(subgroupBroadcast(w.z, 1u));
    (*acc)[c + 1u] = fma(z1, a[2], fma(y1, a[1], fma(x1, a[0], (*acc)[c + 1u])));
    (*acc_b)[c + 1u] = fma(z1, b[2], fma(y1, b[1], fma(x1, b[0], (*acc_b)[c + 1u])));
    let x2 = vec4(subgroupBroadcast(w.x, 2u));
    let y2 = vec4(subgroupBroadcast(w.y, 2u));
    let z2 = vec4(subgroupBroadcast(w.z, 2u));
    (*acc)[c + 2u] = fma(z2, a[2], fma(y2, a[1], fma(x2, a[0], (*acc)[c + 2u])));
    (*acc_b)[c + 2u] = fma(z2, b[2], fma(y2, b[1], fma(x2, b[0], (*acc_b)[c + 2u])));
    let x3 = vec4(subgroupBroadcast(w.x, 3u));
    let y3 = vec4(subgroupBroadcast(w.y, 3u));
    let z3 = vec4(subgroupBroadcast(w.z, 3u));
    (*acc)[c + 3u] = fma(z3, a[2], fma(y3, a[1], fma(x3, a[0], (*acc)[c + 3u])));
    (*acc_b)[c + 3u] = fma(z3, b[2], fma(y3, b[1], fma(x3, b[0], (*acc_b)[c + 3u])));
    let x4 = vec4(subgroupBroadcast(w.x, 4u));
    let y4 = vec4(subgroupBroadcast(w.y, 4u));
    let z4 = vec4(subgroupBroadcast(w.z, 4u));
    (*acc)[c + 4u] = fma(z4, a[2], fma(y4, a[1], fma(x4, a[0], (*acc)[c + 4u])));
    (*acc_b)[c + 4u] = fma(z4, b[2], fma(y4, b[1], fma(x4, b[0], (*acc_b)[c + 4u])));
    let x5 = vec4(subgroupBroadcast(w.x, 5u));
    let y5 = vec4(subgroupBroadcast(w.y, 5u));
    let z5 = vec4(subgroupBroadcast(w.z, 5u));
    (*acc)[c + 5u] = fma(z5, a[2], fma(y5, a[1], fma(x5, a[0], (*acc)[c + 5u])));
    (*acc_b)[c + 5u] = fma(z5, b[2], fma(y5, b[1], fma(x5, b[0], (*acc_b)[c + 5u])));
    let x6 = vec4(subgroupBroadcast(w.x, 6u));
    let y6 = vec4(subgroupBroadcast(w.y, 6u));
    let z6 = vec4(subgroupBroadcast(w.z, 6u));
    (*acc)[c + 6u] = fma(z6, a[2], fma(y6, a[1], fma(x6, a[0], (*acc)[c + 6u])));
    (*acc_b)[c + 6u] = fma(z6, b[2], fma(y6, b[1], fma(x6, b[0], (*acc_b)[c + 6u])));
    let x7 = vec4(subgroupBroadcast(w.x, 7u));
    let y7 = vec4(subgroupBroadcast(w.y, 7u));
    let z7 = vec4(subgroupBroadcast(w.z, 7u));
    (*acc)[c + 7u] = fma(z7, a[2], fma(y7, a[1], fma(x7, a[0], (*acc)[c + 7u])));
    (*acc_b)[c + 7u] = fma(z7, b[2], fma(y7, b[1], fma(x7, b[0], (*acc_b)[c + 7u])));
}

// A 7×7 kernel row for a lane's four pixels: lane l's w and u hold channel
// c + l's taps 0-3 and 4-6, a the lane's seven taps. Each accumulator is
// written once per row: lavapipe blends a value the loop carries with the
// execution mask at every write.
fn fma7(acc: ptr<function, Acc>, c: u32, w: vec4<f32>, u: vec4<f32>, a: array<vec4<f32>, 7>) {
    (*acc)[c + 0u] = taps7((*acc)[c + 0u], subgroupBroadcast(w, 0u), subgroupBroadcast(u, 0u), a);
    (*acc)[c + 1u] = taps7((*acc)[c + 1u], subgroupBroadcast(w, 1u), subgroupBroadcast(u, 1u), a);
    (*acc)[c + 2u] = taps7((*acc)[c + 2u], subgroupBroadcast(w, 2u), subgroupBroadcast(u, 2u), a);
    (*acc)[c + 3u] = taps7((*acc)[c + 3u], subgroupBroadcast(w, 3u), subgroupBroadcast(u, 3u), a);
    (*acc)[c + 4u] = taps7((*acc)[c + 4u], subgroupBroadcast(w, 4u), subgroupBroadcast(u, 4u), a);
    (*acc)[c + 5u] = taps7((*acc)[c + 5u], subgroupBroadcast(w, 5u), subgroupBroadcast(u, 5u), a);
    (*acc)[c + 6u] = taps7((*acc)[c + 6u], subgroupBroadcast(w, 6u), subgroupBroadcast(u, 6u), a);
    (*acc)[c + 7u] = taps7((*acc)[c + 7u], subgroupBroadcast(w, 7u), subgroupBroadcast(u, 7u), a);
}

// fma7 for a lane's eight pixels, a pixels 0-3's taps and b pixels 4-7's
// (the driver computes each broadcast once for both).
fn fma7x2(acc: ptr<function, Acc>, acc_b: ptr<function, Acc>, c: u32, w: vec4<f32>, u: vec4<f32>, a: array<vec4<f32>, 7>, b: array<vec4<f32>, 7>) {
    fma7(acc, c, w, u, a);
    fma7(acc_b, c, w, u, b);
}

// s + x.x·a[0] + … + x.w·a[3] + y.x·a[4] + … + y.z·a[6], in that order (x and
// y the same in every lane).
fn taps7(s: vec4<f32>, x: vec4<f32>, y: vec4<f32>, a: array<vec4<f32>, 7>) -> vec4<f32> {
    let t0 = fma(vec4(x.x), a[0], s);
    let t1 = fma(vec4(x.y), a[1], t0);
    let t2 = fma(vec4(x.z), a[2], t1);
    let t3 = fma(vec4(x.w), a[3], t2);
    let t4 = fma(vec4(y.x), a[4], t3);
    let t5 = fma(vec4(y.y), a[5], t4);
    return fma(vec4(y.z), a[6], t5);
}

// One kernel row of k3 at stride 1 with RL > 1: the lane's eight pixels, a
// dilation apart, over a segment of ten inputs.
fn k3_row8(acc: ptr<function, Acc>, acc_b: ptr<function, Acc>, xbase: u32, iy: i32, ix0: i32, pstep: i32, wi: u32) {
    let s = seg10_step(xbase, iy, ix0, pstep);
    let a = array(vec4(s[0], s[1], s[2], s[3]), vec4(s[1], s[2], s[3], s[4]), vec4(s[2], s[3], s[4], s[5]));
    let b = array(vec4(s[4], s[5], s[6], s[7]), vec4(s[5], s[6], s[7], s[8]), vec4(s[6], s[7], s[8], s[9]));
    fma3x2(acc, acc_b, 0u, w_at(wi), a, b);
    fma3x2(acc, acc_b, 8u, w_at(wi + 8u), a, b);
    if RL > 2u {
        fma3x2(acc, acc_b, 16u, w_at(wi + 16u), a, b);
        fma3x2(acc, acc_b, 24u, w_at(wi + 24u), a, b);
    }
}

// One kernel row of k3 with one channel group (RL = 1: the heads' output
// layers, one to three channels): blocks of four channels, rows 0-3 of the
// tile for the lane's first four pixels, rows 4-7 (the same channels) for its
// next four, so every broadcast weight feeds eight pixels and no row waits
// on a channel the layer does not have. A segment of 8·SW + 2 inputs (a
// dilation apart at stride 1) feeds them.
fn k3_row_fold(acc: ptr<function, Acc>, xbase: u32, iy: i32, ix0: i32, pstep: i32, wi: u32) {
    var s: array<f32, 18>;
    if SW == 1u {
        let v = seg10_step(xbase, iy, ix0, pstep);
        s = array<f32, 18>(v[0], v[1], v[2], v[3], v[4], v[5], v[6], v[7], v[8], v[9], 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0);
    } else {
        s = seg18(xbase, iy, ix0);
    }
    var a: array<vec4<f32>, 3>;
    var b: array<vec4<f32>, 3>;
    for (var j = 0u; j < 3u; j++) {
        a[j] = vec4(s[j], s[j + SW], s[j + 2u * SW], s[j + 3u * SW]);
        b[j] = vec4(s[j + 4u * SW], s[j + 5u * SW], s[j + 6u * SW], s[j + 7u * SW]);
    }
    let w = w_at(wi);
    fold_fma3(acc, 0u, vec4(subgroupBroadcast(w.x, 0u)), vec4(subgroupBroadcast(w.y, 0u)), vec4(subgroupBroadcast(w.z, 0u)), a, b);
    fold_fma3(acc, 1u, vec4(subgroupBroadcast(w.x, 1u)), vec4(subgroupBroadcast(w.y, 1u)), vec4(subgroupBroadcast(w.z, 1u)), a, b);
    fold_fma3(acc, 2u, vec4(subgroupBroadcast(w.x, 2u)), vec4(subgroupBroadcast(w.y, 2u)), vec4(subgroupBroadcast(w.z, 2u)), a, b);
    fold_fma3(acc, 3u, vec4(subgroupBroadcast(w.x, 3u)), vec4(subgroupBroadcast(w.y, 3u)), vec4(subgroupBroadcast(w.z, 3u)), a, b);
}

// Channel r's three taps (x, y, z) into rows r (pixels a) and r + 4 (pixels b).
fn fold_fma3(acc: ptr<function, Acc>, r: u32, x: vec4<f32>, y: vec4<f32>, z: vec4<f32>, a: array<vec4<f32>, 3>, b: array<vec4<f32>, 3>) {
    (*acc)[r] = fma(z, a[2], fma(y, a[1], fma(x, a[0], (*acc)[r])));
    (*acc)[r + 4u] = fma(z, b[2], fma(y, b[1], fma(x, b[0], (*acc)[r + 4u])));
}

// One kernel row of k3: the lane's input segment, then every channel group.
fn k3_row(acc: ptr<function, Acc>, xbase: u32, iy: i32, ix0: i32, pstep: i32, wi: u32) {
    var a0: vec4<f32>;
    var a1: vec4<f32>;
    var a2: vec4<f32>;
    if SW == 1u {
        let v = seg10_step(xbase, iy, ix0, pstep);
        a0 = vec4(v[0], v[1], v[2], v[3]);
        a1 = vec4(v[1], v[2], v[3], v[4]);
        a2 = vec4(v[2], v[3], v[4], v[5]);
    } else {
        let v = seg9(xbase, iy, ix0);
        a0 = vec4(v[0], v[2], v[4], v[6]);
        a1 = vec4(v[1], v[3], v[5], v[7]);
        a2 = vec4(v[2], v[4], v[6], v[8]);
    }
    fma3(acc, 0u, w_at(wi), a0, a1, a2);
    if RL > 1u {
        fma3(acc, 8u, w_at(wi + 8u), a0, a1, a2);
    }
    if RL > 2u {
        fma3(acc, 16u, w_at(wi + 16u), a0, a1, a2);
        fma3(acc, 24u, w_at(wi + 24u), a0, a1, a2);
    }
}

// One kernel row of k7: a segment of 4·SW + 6 inputs feeds all seven taps;
// the lane's vec4s wi (taps 0-3) and wi + 8·RL (taps 4-6) per channel group.
fn k7_row(acc: ptr<function, Acc>, xbase: u32, iy: i32, ix0: i32, wi: u32) {
    let seg = seg18(xbase, iy, ix0);
    let s = SW;
    let a0 = vec4(seg[0], seg[s], seg[2u * s], seg[3u * s]);
    let a1 = vec4(seg[1], seg[1u + s], seg[1u + 2u * s], seg[1u + 3u * s]);
    let a2 = vec4(seg[2], seg[2u + s], seg[2u + 2u * s], seg[2u + 3u * s]);
    let a3 = vec4(seg[3], seg[3u + s], seg[3u + 2u * s], seg[3u + 3u * s]);
    let a4 = vec4(seg[4], seg[4u + s], seg[4u + 2u * s], seg[4u + 3u * s]);
    let a5 = vec4(seg[5], seg[5u + s], seg[5u + 2u * s], seg[5u + 3u * s]);
    let a6 = vec4(seg[6], seg[6u + s], seg[6u + 2u * s], seg[6u + 3u * s]);
    let cb = 8u * RL;
    let a = array(a0, a1, a2, a3, a4, a5, a6);
    fma7(acc, 0u, w_at(wi), w_at(wi + cb), a);
    if RL > 1u {
        fma7(acc, 8u, w_at(wi + 8u), w_at(wi + cb + 8u), a);
    }
    if RL > 2u {
        fma7(acc, 16u, w_at(wi + 16u), w_at(wi + cb + 16u), a);
        fma7(acc, 24u, w_at(wi + 24u), w_at(wi + cb + 24u), a);
    }
}

// One kernel row of k7 with two channel groups: the lane's eight pixels over
// a segment of 8·SW + 6 inputs, so each broadcast weight feeds twice the
// pixels (weights are the dearer loads) at k7_row's register footprint.
fn k7_row8(acc: ptr<function, Acc>, acc_b: ptr<function, Acc>, xbase: u32, iy: i32, ix0: i32, wi: u32) {
    let seg = seg22(xbase, iy, ix0);
    let s = SW;
    // Written out: built in a loop over taps, the vectors stay in memory
    // (the kernel ran 3.6 times as long).
    let a0 = vec4(seg[0], seg[0u + s], seg[0u + 2u * s], seg[0u + 3u * s]);
    let a1 = vec4(seg[1], seg[1u + s], seg[1u + 2u * s], seg[1u + 3u * s]);
    let a2 = vec4(seg[2], seg[2u + s], seg[2u + 2u * s], seg[2u + 3u * s]);
    let a3 = vec4(seg[3], seg[3u + s], seg[3u + 2u * s], seg[3u + 3u * s]);
    let a4 = vec4(seg[4], seg[4u + s], seg[4u + 2u * s], seg[4u + 3u * s]);
    let a5 = vec4(seg[5], seg[5u + s], seg[5u + 2u * s], seg[5u + 3u * s]);
    let a6 = vec4(seg[6], seg[6u + s], seg[6u + 2u * s], seg[6u + 3u * s]);
    let b0 = vec4(seg[0u + 4u * s], seg[0u + 5u * s], seg[0u + 6u * s], seg[0u + 7u * s]);
    let b1 = vec4(seg[1u + 4u * s], seg[1u + 5u * s], seg[1u + 6u * s], seg[1u + 7u * s]);
    let b2 = vec4(seg[2u + 4u * s], seg[2u + 5u * s], seg[2u + 6u * s], seg[2u + 7u * s]);
    let b3 = vec4(seg[3u + 4u * s], seg[3u + 5u * s], seg[3u + 6u * s], seg[3u + 7u * s]);
    let b4 = vec4(seg[4u + 4u * s], seg[4u + 5u * s], seg[4u + 6u * s], seg[4u + 7u * s]);
    let b5 = vec4(seg[5u + 4u * s], seg[5u + 5u * s], seg[5u + 6u * s], seg[5u + 7u * s]);
    let b6 = vec4(seg[6u + 4u * s], seg[6u + 5u * s], seg[6u + 6u * s], seg[6u + 7u * s]);
    let cb = 8u * RL;
    let a = array(a0, a1, a2, a3, a4, a5, a6);
    let b = array(b0, b1, b2, b3, b4, b5, b6);
    fma7x2(acc, acc_b, 0u, w_at(wi), w_at(wi + cb), a, b);
    if RL > 1u {
        fma7x2(acc, acc_b, 8u, w_at(wi + 8u), w_at(wi + cb + 8u), a, b);
    }
}

// Output channel co from accumulator row v: pixels px0 + j·pstep of row oy
// (k1: of the flattened image), those left of `width`.
fn store_co(v: vec4<f32>, co: u32, ok: bool, bv: f32, n: u32, oy: u32, px0: u32, pstep: u32, width: u32, flags: u32) {
    if !ok {
        return;
    }
    let act = epi_act(flags);
    let row = (n * p.cout + co) * p.oh * p.ow + oy * p.ow;
    for (var j = 0u; j < 4u; j++) {
        let px = px0 + j * pstep;
        if px < width {
            var y = v[j] + bv;
            if (flags & EPI_RES) != 0u {
                y += res[p.res_off + row + px];
            }
            out[p.out_off + row + px] = activate_by(y, act);
        }
    }
}

// Once per tile, after the sums: the accumulators are read once.
fn store_all(acc: ptr<function, Acc>, co0: u32, co_end: u32, live: bool, n: u32, oy: u32, px0: u32, pstep: u32, width: u32, lid: u32) {
    let flags = p.flags;
    var b: array<f32, GROUPS>;
    if (flags & EPI_BIAS) != 0u {
        for (var j = 0u; j < RL; j++) {
            b[j] = bias[min(co0 + 8u * j + lid, co_end - 1u)];
        }
    }
    for (var r = 0u; r < 8u * RL; r++) {
        store_co((*acc)[r], co0 + r, live && co0 + r < co_end, lane_row(b, r), n, oy, px0, pstep, width, flags);
    }
}

// Block `y` of `cpb` output channels: its group, first channel and end.
fn channel_block(y: u32, cpb: u32) -> vec3<u32> {
    let cout_g = p.cout / p.groups;
    let g = y / p.co_blocks;
    let co0 = g * cout_g + (y % p.co_blocks) * cpb;
    return vec3<u32>(g, co0, min(co0 + cpb, (g + 1u) * cout_g));
}

// The kernel rows [x, y] that reach the input for some output row in
// [oy_lo, oy_hi] (x > y when none does).
fn row_span(oy_lo: i32, oy_hi: i32) -> vec2<u32> {
    let dh = i32(p.dh);
    let kh = i32(p.kh);
    // Input rows move down with ky and with the output row: the highest
    // output row decides the first kernel row, the lowest the last.
    let iy_hi = oy_hi * i32(p.sh) - i32(p.ph);
    let iy_lo = oy_lo * i32(p.sh) - i32(p.ph);
    var first = kh;
    var last = -1;
    for (var ky = kh - 1; ky >= 0; ky--) {
        if iy_hi + ky * dh >= 0 {
            first = ky;
        }
    }
    for (var ky = 0; ky < kh; ky++) {
        if iy_lo + ky * dh < i32(p.h) {
            last = ky;
        }
    }
    return vec2<u32>(u32(first), u32(max(last, first - 1)));
}

@compute @workgroup_size(8)
fn k3(@builtin(workgroup_id) wg: vec3<u32>, @builtin(local_invocation_index) lid: u32) {
    let n = wg.z;
    let cin_g = p.cin / p.groups;
    let cb = 8u * RL;
    // One channel group takes blocks of four channels at eight pixels per
    // lane (k3_row_fold); the packed weights hold four per block then.
    let fold = RL == 1u;
    let blk = channel_block(wg.y, select(cb, 4u, fold));
    let g = blk.x;
    let co0 = blk.y;
    let co_end = blk.z;
    // Stride 1: a lane's px pixels are a dilation apart, tiles of a row
    // come in runs of pstep that interleave over px·pstep columns.
    let pstep = select(1u, p.dw, SW == 1u);
    // Eight pixels per lane at stride 1 and in folded blocks, four at stride
    // 2 with more than one channel group: each variant compiles one body
    // only, since a fresh machine spends a second or so on each.
    let wide = SW == 1u && RL > 1u;
    let px = select(4u, 8u, wide || fold);
    let chunks = (p.ow + px * pstep - 1u) / (px * pstep) * pstep;
    let tiles = p.oh * chunks;
    let live = wg.x * 8u + lid < tiles;
    let tile = min(wg.x * 8u + lid, tiles - 1u);
    let oy = tile / chunks;
    let t = tile % chunks;
    let ox0 = (t / pstep) * px * pstep + t % pstep;
    let iy0 = i32(oy * p.sh) - i32(p.ph);
    let ix0 = i32(ox0 * SW) - i32(p.pw);
    let dh = i32(p.dh);
    let ps = i32(pstep);
    var acc: Acc;
    var acc_b: Acc;
    // Kernel rows [ky0, ky1] reach the input for some row of the workgroup's
    // tiles (computed from the workgroup alone, so every lane agrees); the
    // others only add zeros and are skipped: at large dilations (ASPP)
    // most of them.
    let rows = row_span(i32(min(wg.x * 8u, tiles - 1u) / chunks), i32(min(wg.x * 8u + 7u, tiles - 1u) / chunks));
    let ky0 = rows.x;
    let ky1 = rows.y;
    // Lane lid's weights: vec4 ((block·cin_g + ci)·kh + ky)·cb + 8·group + lid.
    var wi = wg.y * p.w_stride + lid + ky0 * cb;
    var xbase = p.x_off + (n * p.cin + g * cin_g) * p.h * p.w;
    // One kernel row per iteration: a longer body spills the accumulators.
    var ky = ky0;
    let iy_first = iy0 + i32(ky0) * dh;
    var iy = iy_first;
    let skipped = (p.kh - (ky1 + 1u - ky0)) * cb;
    for (var r = 0u; r < cin_g * (ky1 + 1u - ky0); r++) {
        if wide {
            k3_row8(&acc, &acc_b, xbase, iy, ix0, ps, wi);
        } else if fold {
            k3_row_fold(&acc, xbase, iy, ix0, ps, wi);
        } else {
            k3_row(&acc, xbase, iy, ix0, ps, wi);
        }
        wi += cb;
        ky += 1u;
        iy += dh;
        if ky > ky1 {
            ky = ky0;
            iy = iy_first;
            xbase += p.h * p.w;
            wi += skipped;
        }
    }
    if fold {
        let flags = p.flags;
        var b: array<f32, GROUPS>;
        if (flags & EPI_BIAS) != 0u {
            b[0] = bias[min(co0 + lid, co_end - 1u)];
        }
        for (var r = 0u; r < 4u; r++) {
            let ok = live && co0 + r < co_end;
            let bv = lane_row(b, r);
            store_co(acc[r], co0 + r, ok, bv, n, oy, ox0, pstep, p.ow, flags);
            store_co(acc[r + 4u], co0 + r, ok, bv, n, oy, ox0 + 4u * pstep, pstep, p.ow, flags);
        }
    } else {
        store_all(&acc, co0, co_end, live, n, oy, ox0, pstep, p.ow, lid);
        if wide {
            store_all(&acc_b, co0, co_end, live, n, oy, ox0 + 4u * pstep, pstep, p.ow, lid);
        }
    }
}

@compute @workgroup_size(8)
fn k7(@builtin(workgroup_id) wg: vec3<u32>, @builtin(local_invocation_index) lid: u32) {
    let n = wg.z;
    let cin_g = p.cin / p.groups;
    let cb = 8u * RL;
    let blk = channel_block(wg.y, cb);
    // Two channel groups: eight pixels per lane (k7_row8), else four.
    let wide = RL == 2u;
    let px = select(4u, 8u, wide);
    let chunks = (p.ow + px - 1u) / px;
    let tiles = p.oh * chunks;
    let live = wg.x * 8u + lid < tiles;
    let tile = min(wg.x * 8u + lid, tiles - 1u);
    let oy = tile / chunks;
    let ox0 = (tile % chunks) * px;
    let iy0 = i32(oy * p.sh) - i32(p.ph);
    let ix0 = i32(ox0 * SW) - i32(p.pw);
    var acc: Acc;
    var acc_b: Acc;
    // Lane lid's weights: vec4 ((block·cin_g + ci)·7 + ky)·2·cb + half·cb + 8·group + lid.
    var wi = wg.y * p.w_stride + lid;
    var xbase = p.x_off + (n * p.cin + blk.x * cin_g) * p.h * p.w;
    var ky = 0u;
    var iy = iy0;
    for (var r = 0u; r < cin_g * 7u; r++) {
        if wide {
            k7_row8(&acc, &acc_b, xbase, iy, ix0, wi);
        } else {
            k7_row(&acc, xbase, iy, ix0, wi);
        }
        wi += 2u * cb;
        ky += 1u;
        iy += i32(p.dh);
        if ky == 7u {
            ky = 0u;
            iy = iy0;
            xbase += p.h * p.w;
        }
    }
    store_all(&acc, blk.y, blk.z, live, n, oy, ox0, 1u, p.ow, lid);
    if wide {
        store_all(&acc_b, blk.y, blk.z, live, n, oy, ox0 + 4u, 1u, p.ow, lid);
    }
}

// Workgroups run channel blocks fastest (wg.x; pixels in wg.y): the tile's
// input column stays in cache while every block of channels reads it, and
// the weights, smaller than the image at every shape served, are re-read.
@compute @workgroup_size(8)
fn k1(@builtin(workgroup_id) wg: vec3<u32>, @builtin(local_invocation_index) lid: u32) {
    let n = wg.z;
    let cin_g = p.cin / p.groups;
    let cb = 8u * RL;
    let blk = channel_block(wg.x, 8u * RL);
    let g = blk.x;
    let co0 = blk.y;
    let co_end = blk.z;
    // Pixels 4q..4q+3 of the flattened image (its size a multiple of 4).
    let hw = p.h * p.w;
    let quads = hw / 4u;
    let live = wg.y * 8u + lid < quads;
    let q = min(wg.y * 8u + lid, quads - 1u);
    var acc: Acc;
    // Lane lid's weights: vec4 (block·ceil(cin_g/4) + c4)·cb + 8·group + lid
    // holds input channels 4·c4..4·c4+3 (zeros past cin_g).
    var wi = wg.x * p.w_stride + lid;
    var xq = (p.x_off + (n * p.cin + g * cin_g) * hw) / 4u + q;
    let step = hw / 4u;
    let c4 = cin_g / 4u;
    for (var c = 0u; c < c4; c++) {
        let a0 = x_texel(i32(xq));
        let a1 = x_texel(i32(xq + step));
        let a2 = x_texel(i32(xq + 2u * step));
        let a3 = x_texel(i32(xq + 3u * step));
        fma4(&acc, 0u, w_at(wi), a0, a1, a2, a3);
        if RL > 1u {
            fma4(&acc, 8u, w_at(wi + 8u), a0, a1, a2, a3);
        }
        if RL > 2u {
            fma4(&acc, 16u, w_at(wi + 16u), a0, a1, a2, a3);
            fma4(&acc, 24u, w_at(wi + 24u), a0, a1, a2, a3);
        }
        wi += cb;
        xq += 4u * step;
    }
    // The last 1-3 input channels (their missing neighbours weigh zero).
    let rest = cin_g - 4u * c4;
    if rest > 0u {
        let a0 = x_texel(i32(xq));
        let a1 = select(vec4<f32>(0.0), x_texel(i32(min(xq + step, xq + (rest - 1u) * step))), rest > 1u);
        let a2 = select(vec4<f32>(0.0), x_texel(i32(min(xq + 2u * step, xq + (rest - 1u) * step))), rest > 2u);
        let a3 = vec4<f32>(0.0);
        fma4(&acc, 0u, w_at(wi), a0, a1, a2, a3);
        if RL > 1u {
            fma4(&acc, 8u, w_at(wi + 8u), a0, a1, a2, a3);
        }
        if RL > 2u {
            fma4(&acc, 16u, w_at(wi + 16u), a0, a1, a2, a3);
            fma4(&acc, 24u, w_at(wi + 24u), a0, a1, a2, a3);
        }
    }
    // As one output row of hw pixels.
    store_all(&acc, co0, co_end, live, n, 0u, 4u * q, 1u, hw, lid);
}
