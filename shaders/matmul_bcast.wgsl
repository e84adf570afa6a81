// C = act(alpha · A · B + bias + res) for SIMD CPU drivers (lavapipe), A (m×k) and
// B (k×n) row-major, k and n multiples of 4. A workgroup of 8 lanes owns
// 8·RL rows by 32 columns of C (64 with WIDE): each lane loads four columns
// of B (eight with WIDE) and one row of A per group of eight rows (group g's
// from texel ar[g] on), and the A values reach every lane by subgroup
// broadcast (bcast.wgsl), so each loaded B value feeds 8·RL rows.
// Sums run over k ascending, as in `matmul_ref`.
//
// A and B arrive as rgba32float texels (recorder::Binding::Texels, copied
// there before the dispatch): a CPU driver loads a texel for all eight lanes
// with plain vector loads, where a storage load at a per-lane address costs
// a bounds-checked branch per lane and component. That is most of this
// kernel's loads: 1024³ runs about 1.4 times as fast on lavapipe (Zen 3).
// They are read-only storage textures, not sampled ones: lavapipe's sampled
// fetch resolves a mip level in its call, and the product ran 1.3–1.4 times
// as fast on storage images.

// Groups of 8 rows per workgroup: 1, 2, 4 or 8 (GROUPS, the most, sizes Acc).
override RL: u32 = 4u;
const GROUPS: u32 = 8u;

// Params (group 0, binding 0) is generated from the Rust `Params` of
// src/ops/matmul.rs; Acc, fma4 and the epilogue flags come from bcast.wgsl.
// Offsets, leading dimensions and batch strides are multiples of 4 here.

@group(0) @binding(0) var<uniform> p: Params;
@group(0) @binding(1) var a: texture_storage_2d<rgba32float, read>;
@group(0) @binding(2) var b: texture_storage_2d<rgba32float, read>;
@group(0) @binding(3) var<storage, read> bias: array<f32>;
@group(0) @binding(4) var<storage, read_write> c: array<vec4<f32>>;
// Laid out as C (p.res_off its first element, ldc and c_batch apart), as
// texels too: a 1×1 convolution's residual. (As a storage buffer its 32
// per-lane loads took a CPU driver 1.5 s more to compile.)
@group(0) @binding(5) var res: texture_storage_2d<rgba32float, read>;

// Texel i of a texel binding: TEXEL_ROW (4096) to a row.
fn a_at(i: u32) -> vec4<f32> {
    return textureLoad(a, vec2<u32>(i & 4095u, i >> 12u));
}

fn b_at(i: u32) -> vec4<f32> {
    return textureLoad(b, vec2<u32>(i & 4095u, i >> 12u));
}

fn res_at(i: u32) -> vec4<f32> {
    return textureLoad(res, vec2<u32>(i & 4095u, i >> 12u));
}

// Once per tile, after the sums: the bias on the accumulators, then the
// rest of the epilogue and one vec4 store per row in a loop over the rows
// that the driver keeps rolled (its count is only known at run time; the
// like of it in conv_bcast.wgsl, over min(8·RL, co_end − co0) channels, took
// lavapipe 35 s to compile, so time the first use of any change here:
// HEIGHTFORMER_BENCH_FIRST). Written out row by row, the residual loads,
// activations and bounds-checked per-lane stores were most of the kernel's
// code: a CPU driver spent seconds compiling them. The loop reads the rows
// from `t`, a copy made at constant indices, so `acc` itself stays in
// registers through the sums. cq and rq: the lane's first vec4 of C and
// texel of res.
fn store_all(acc: ptr<function, Acc>, row0: u32, live: bool, cq: u32, rq: u32, col: u32, lid: u32) {
    let flags = p.flags;
    let alpha = p.alpha;
    // A column bias: the lane's four columns, the same for all its rows.
    var col_bias = vec4<f32>(0.0);
    var row_bias: array<f32, GROUPS>;
    if (flags & (EPI_BIAS | EPI_BIAS_ROWS)) == EPI_BIAS {
        let o = p.bias_off + col;
        col_bias = vec4<f32>(bias[o], bias[o + 1u], bias[o + 2u], bias[o + 3u]);
    }
    if (flags & (EPI_BIAS | EPI_BIAS_ROWS)) == (EPI_BIAS | EPI_BIAS_ROWS) {
        for (var j = 0u; j < RL; j++) {
            row_bias[j] = bias[p.bias_off + min(row0 + 8u * j + lid, p.m - 1u)];
        }
    }
    var t: Acc;
    for (var r = 0u; r < 8u * RL; r++) {
        t[r] = alpha * (*acc)[r] + col_bias + vec4<f32>(lane_row(row_bias, r));
    }
    let act = epi_act(flags);
    let ldc4 = p.ldc / 4u;
    let rows = min(8u * RL, p.m - row0);
    for (var r = 0u; r < rows; r++) {
        var v = t[r];
        if (flags & EPI_RES) != 0u {
            v += res_at(rq + (row0 + r) * ldc4);
        }
        v = activate4_by(v, act);
        if live {
            c[cq + (row0 + r) * ldc4] = v;
        }
    }
}

// Two steps of four k per pass (step8) instead of one (step4): each
// accumulator is written half as often per step (see fma8), but the longer
// body measured 3–7 % slower on lavapipe (Zen 3) for sums shorter than 1024
// and 7–10 % faster for longer ones, and a variant costs a CPU driver
// seconds to compile; matmul.rs picks it for long sums of large products.
override LONG: bool = false;

// Step q of the sum: four rows of B from texel bq, A's texel q of the
// lane's rows (from ar), into all 8·RL rows of the tile. The groups are
// written out, not looped over: a loop over RL with this body is too large
// for the driver to unroll, and the tile then lives in memory indexed at run
// time (three times as slow).
fn step4(acc: ptr<function, Acc>, bq: u32, ldb4: u32, ar: array<u32, GROUPS>, q: u32) {
    let b0 = b_at(bq);
    let b1 = b_at(bq + ldb4);
    let b2 = b_at(bq + 2u * ldb4);
    let b3 = b_at(bq + 3u * ldb4);
    fma4(acc, 0u, a_at(ar[0] + q), b0, b1, b2, b3);
    if RL > 1u {
        fma4(acc, 8u, a_at(ar[1] + q), b0, b1, b2, b3);
    }
    if RL > 2u {
        fma4(acc, 16u, a_at(ar[2] + q), b0, b1, b2, b3);
        fma4(acc, 24u, a_at(ar[3] + q), b0, b1, b2, b3);
    }
    if RL > 4u {
        fma4(acc, 32u, a_at(ar[4] + q), b0, b1, b2, b3);
        fma4(acc, 40u, a_at(ar[5] + q), b0, b1, b2, b3);
        fma4(acc, 48u, a_at(ar[6] + q), b0, b1, b2, b3);
        fma4(acc, 56u, a_at(ar[7] + q), b0, b1, b2, b3);
    }
}

// Eight rows of B from texel bq, ldb4 apart; without `two`, the last four
// are zeros (see step8).
fn b_rows8(bq: u32, ldb4: u32, two: bool) -> array<vec4<f32>, 8> {
    let z = vec4<f32>(0.0);
    return array(b_at(bq), b_at(bq + ldb4), b_at(bq + 2u * ldb4), b_at(bq + 3u * ldb4),
        select(z, b_at(bq + 4u * ldb4), two), select(z, b_at(bq + 5u * ldb4), two),
        select(z, b_at(bq + 6u * ldb4), two), select(z, b_at(bq + 7u * ldb4), two));
}

// Steps q and q + 1 of the sum (B's rows from texel bq, A's texels q and
// q + 1 of the lane's rows) into all 8·RL rows of the tile. Without
// `two` the second step's operands are zeros, both of them: a zero times
// whatever lies past the operands (NaN, say) would not vanish.
fn step8(acc: ptr<function, Acc>, bq: u32, ldb4: u32, ar: array<u32, GROUPS>, q: u32, two: bool) {
    let z = vec4<f32>(0.0);
    let b = b_rows8(bq, ldb4, two);
    fma8(acc, 0u, a_at(ar[0] + q), select(z, a_at(ar[0] + q + 1u), two), b);
    if RL > 1u {
        fma8(acc, 8u, a_at(ar[1] + q), select(z, a_at(ar[1] + q + 1u), two), b);
    }
    if RL > 2u {
        fma8(acc, 16u, a_at(ar[2] + q), select(z, a_at(ar[2] + q + 1u), two), b);
        fma8(acc, 24u, a_at(ar[3] + q), select(z, a_at(ar[3] + q + 1u), two), b);
    }
    if RL > 4u {
        fma8(acc, 32u, a_at(ar[4] + q), select(z, a_at(ar[4] + q + 1u), two), b);
        fma8(acc, 40u, a_at(ar[5] + q), select(z, a_at(ar[5] + q + 1u), two), b);
        fma8(acc, 48u, a_at(ar[6] + q), select(z, a_at(ar[6] + q + 1u), two), b);
        fma8(acc, 56u, a_at(ar[7] + q), select(z, a_at(ar[7] + q + 1u), two), b);
    }
}

// With LONG only: two texels of B per lane, its four columns at texel col4
// and four more at col4b, eight texels to the right (64 columns per
// workgroup). Each texel of A then feeds twice the columns, and each
// broadcast value of A eight vectors of B instead of four.
override WIDE: bool = false;

// step8 over both of the lane's texels of B (from bq and bq2), into acc and
// acc2.
fn step8w(acc: ptr<function, Acc>, acc2: ptr<function, Acc>, bq: u32, bq2: u32, ldb4: u32, ar: array<u32, GROUPS>, q: u32, two: bool) {
    let z = vec4<f32>(0.0);
    let b = b_rows8(bq, ldb4, two);
    let d = b_rows8(bq2, ldb4, two);
    fma8x2(acc, acc2, 0u, a_at(ar[0] + q), select(z, a_at(ar[0] + q + 1u), two), b, d);
    if RL > 1u {
        fma8x2(acc, acc2, 8u, a_at(ar[1] + q), select(z, a_at(ar[1] + q + 1u), two), b, d);
    }
    if RL > 2u {
        fma8x2(acc, acc2, 16u, a_at(ar[2] + q), select(z, a_at(ar[2] + q + 1u), two), b, d);
        fma8x2(acc, acc2, 24u, a_at(ar[3] + q), select(z, a_at(ar[3] + q + 1u), two), b, d);
    }
    if RL > 4u {
        fma8x2(acc, acc2, 32u, a_at(ar[4] + q), select(z, a_at(ar[4] + q + 1u), two), b, d);
        fma8x2(acc, acc2, 40u, a_at(ar[5] + q), select(z, a_at(ar[5] + q + 1u), two), b, d);
        fma8x2(acc, acc2, 48u, a_at(ar[6] + q), select(z, a_at(ar[6] + q + 1u), two), b, d);
        fma8x2(acc, acc2, 56u, a_at(ar[7] + q), select(z, a_at(ar[7] + q + 1u), two), b, d);
    }
}

// fma8 into two tiles (rows c..c+7 of acc with b, of acc2 with d), each
// value of A broadcast once for both.
fn fma8x2(acc: ptr<function, Acc>, acc2: ptr<function, Acc>, c: u32, w: vec4<f32>, v: vec4<f32>, b: array<vec4<f32>, 8>, d: array<vec4<f32>, 8>) {
    row8x2(acc, acc2, c + 0u, subgroupBroadcast(w, 0u), subgroupBroadcast(v, 0u), b, d);
    row8x2(acc, acc2, c + 1u, subgroupBroadcast(w, 1u), subgroupBroadcast(v, 1u), b, d);
    row8x2(acc, acc2, c + 2u, subgroupBroadcast(w, 2u), subgroupBroadcast(v, 2u), b, d);
    row8x2(acc, acc2, c + 3u, subgroupBroadcast(w, 3u), subgroupBroadcast(v, 3u), b, d);
    row8x2(acc, acc2, c + 4u, subgroupBroadcast(w, 4u), subgroupBroadcast(v, 4u), b, d);
    row8x2(acc, acc2, c + 5u, subgroupBroadcast(w, 5u), subgroupBroadcast(v, 5u), b, d);
    row8x2(acc, acc2, c + 6u, subgroupBroadcast(w, 6u), subgroupBroadcast(v, 6u), b, d);
    row8x2(acc, acc2, c + 7u, subgroupBroadcast(w, 7u), subgroupBroadcast(v, 7u), b, d);
}

fn row8x2(acc: ptr<function, Acc>, acc2: ptr<function, Acc>, r: u32, x: vec4<f32>, y: vec4<f32>, b: array<vec4<f32>, 8>, d: array<vec4<f32>, 8>) {
    (*acc)[r] = madd8((*acc)[r], x, y, b);
    (*acc2)[r] = madd8((*acc2)[r], x, y, d);
}

// Rows c..c+7 over eight steps of the sum: lane l's w and v hold row c + l's
// values of steps 0-3 and 4-7, b each lane's own eight rows of B. Each
// accumulator is written once: lavapipe blends a value the loop carries with
// the execution mask at every write, so the eight steps cost one blend.
fn fma8(acc: ptr<function, Acc>, c: u32, w: vec4<f32>, v: vec4<f32>, b: array<vec4<f32>, 8>) {
    (*acc)[c + 0u] = madd8((*acc)[c + 0u], subgroupBroadcast(w, 0u), subgroupBroadcast(v, 0u), b);
    (*acc)[c + 1u] = madd8((*acc)[c + 1u], subgroupBroadcast(w, 1u), subgroupBroadcast(v, 1u), b);
    (*acc)[c + 2u] = madd8((*acc)[c + 2u], subgroupBroadcast(w, 2u), subgroupBroadcast(v, 2u), b);
    (*acc)[c + 3u] = madd8((*acc)[c + 3u], subgroupBroadcast(w, 3u), subgroupBroadcast(v, 3u), b);
    (*acc)[c + 4u] = madd8((*acc)[c + 4u], subgroupBroadcast(w, 4u), subgroupBroadcast(v, 4u), b);
    (*acc)[c + 5u] = madd8((*acc)[c + 5u], subgroupBroadcast(w, 5u), subgroupBroadcast(v, 5u), b);
    (*acc)[c + 6u] = madd8((*acc)[c + 6u], subgroupBroadcast(w, 6u), subgroupBroadcast(v, 6u), b);
    (*acc)[c + 7u] = madd8((*acc)[c + 7u], subgroupBroadcast(w, 7u), subgroupBroadcast(v, 7u), b);
}

// s + x.x·b[0] + … + y.w·b[7], in that order (x and y the same in every lane).
fn madd8(s: vec4<f32>, x: vec4<f32>, y: vec4<f32>, b: array<vec4<f32>, 8>) -> vec4<f32> {
    let t0 = fma(vec4(x.x), b[0], s);
    let t1 = fma(vec4(x.y), b[1], t0);
    let t2 = fma(vec4(x.z), b[2], t1);
    let t3 = fma(vec4(x.w), b[3], t2);
    let t4 = fma(vec4(y.x), b[4], t3);
    let t5 = fma(vec4(y.y), b[5], t4);
    let t6 = fma(vec4(y.z), b[6], t5);
    return fma(vec4(y.w), b[7], t6);
}

// p.flags bit (ROWS_FASTEST in matmul.rs): workgroups run blocks of rows
// fastest (wg.x; columns in wg.y), where B is the larger operand: its block
// of columns then stays in cache while every block of rows reads it.
const ROWS_FASTEST: u32 = 64u;

@compute @workgroup_size(8)
fn main(@builtin(workgroup_id) wg: vec3<u32>, @builtin(local_invocation_index) lid: u32) {
    let rows_fastest = (p.flags & ROWS_FASTEST) != 0u;
    let row0 = select(wg.y, wg.x, rows_fastest) * 8u * RL;
    let colg = select(wg.x, wg.y, rows_fastest);
    let n4 = p.n / 4u;
    // Texels of B per workgroup.
    let span = select(8u, 16u, WIDE);
    let live = colg * span + lid < n4;
    let col4 = min(colg * span + lid, n4 - 1u);
    let live2 = colg * span + 8u + lid < n4;
    let col4b = min(colg * span + 8u + lid, n4 - 1u);
    let lda4 = p.lda / 4u;
    let ldb4 = p.ldb / 4u;
    let abase = (p.a_off + wg.z * p.a_batch) / 4u;
    // The lane's rows of A, one per group of eight (rows past m repeat the
    // last; their sums are not stored).
    var ar: array<u32, GROUPS>;
    for (var g = 0u; g < GROUPS; g++) {
        ar[g] = abase + min(row0 + 8u * g + lid, p.m - 1u) * lda4;
    }
    var bq = (p.b_off + wg.z * p.b_batch) / 4u + col4;
    var bq2 = (p.b_off + wg.z * p.b_batch) / 4u + col4b;
    var acc: Acc;
    var acc2: Acc;
    let k4 = p.k / 4u;
    if LONG {
        // Two steps of four k per pass (fma8); an odd last step reads zeros.
        for (var q = 0u; q < k4; q += 2u) {
            if WIDE {
                step8w(&acc, &acc2, bq, bq2, ldb4, ar, q, q + 1u < k4);
                bq2 += 8u * ldb4;
            } else {
                step8(&acc, bq, ldb4, ar, q, q + 1u < k4);
            }
            bq += 8u * ldb4;
        }
    } else {
        for (var q = 0u; q < k4; q++) {
            step4(&acc, bq, ldb4, ar, q);
            bq += 4u * ldb4;
        }
    }
    let cq = (p.c_off + wg.z * p.c_batch) / 4u + col4;
    let rq = (p.res_off + wg.z * p.c_batch) / 4u + col4;
    store_all(&acc, row0, live, cq, rq, 4u * col4, lid);
    if WIDE {
        let cq2 = (p.c_off + wg.z * p.c_batch) / 4u + col4b;
        let rq2 = (p.res_off + wg.z * p.c_batch) / 4u + col4b;
        store_all(&acc2, row0, live2, cq2, rq2, 4u * col4b, lid);
    }
}
