// Batched C = alpha * op(A) * op(B) (+ bias over columns) (+ activation).
//
// Register blocking without shared memory: each invocation owns TM rows by 8
// columns of C. The rows of a workgroup are uniform across its invocations, so
// loads of A are uniform (one scalar load broadcast to every lane on SIMD CPU
// drivers) while each lane's B values are contiguous. On lavapipe this beats
// shared-memory tiling, whose barriers serialise the lanes.
//
// `wide` is the large-product kernel: 16 rows of A (packed in blocks, or rows
// of a row-major A read in place) come through a uniform-buffer window (one
// per dispatch), whose loads are much cheaper than uniform storage loads on
// CPU drivers; each invocation owns 16 rows by 16 columns.

override TRANS_A: bool = false;
override TRANS_B: bool = false;
override HAS_BIAS: bool = false;
// Bias indexed by row (convolution channels) instead of column.
override BIAS_ROWS: bool = false;
// B untransposed with ldb, offsets and batch stride multiples of 4.
override B_VEC4: bool = false;
// `wide`: the window holds rows of a row-major A (a_off and lda in vec4s)
// instead of the blocked layout.
override A_ROWS: bool = false;

const TM: u32 = 8u;
const WG: u32 = 64u;

// Params (group 0, binding 0) is generated from the Rust `Params` of src/ops/matmul.rs.

@group(0) @binding(0) var<uniform> p: Params;
@group(0) @binding(1) var<storage, read> a: array<f32>;
@group(0) @binding(2) var<storage, read> b: array<vec4<f32>>;
@group(0) @binding(3) var<storage, read> bias: array<f32>;
@group(0) @binding(4) var<storage, read_write> c: array<f32>;
// One window of A (`wide`). Blocked layout: vec4 j·kc + kk holds rows
// 4j..4j+3 of a block of 16 at column kk of a chunk (see `pack_blocks`).
// A_ROWS: 16 rows of a row-major A, row r at vec4 a_off + r·lda.
@group(0) @binding(5) var<uniform> aw: array<vec4<f32>, 4096>;

fn a_at(base: u32, row: u32, kk: u32) -> f32 {
    if TRANS_A {
        return a[base + kk * p.lda + row];
    }
    return a[base + row * p.lda + kk];
}

fn b_at(base: u32, kk: u32, col: u32) -> f32 {
    var i = base + kk * p.ldb + col;
    if TRANS_B {
        i = base + col * p.ldb + kk;
    }
    return b[i >> 2u][i & 3u];
}

fn b_vec(base: u32, kk: u32, col: u32) -> vec4<f32> {
    if B_VEC4 {
        return b[(base + kk * p.ldb + col) >> 2u];
    }
    return vec4<f32>(b_at(base, kk, col), b_at(base, kk, col + 1u), b_at(base, kk, col + 2u), b_at(base, kk, col + 3u));
}

// Each invocation owns TM rows by 8 columns (two vec4 halves): two B loads
// per k feed 2·TM vector FMAs.
@compute @workgroup_size(64)
fn main(@builtin(workgroup_id) wg: vec3<u32>, @builtin(local_invocation_index) lid: u32) {
    let col = (wg.x * WG + lid) * 8u;
    let row0 = wg.y * TM;
    let batch = wg.z;
    let ab = p.a_off + batch * p.a_batch;
    let bb = p.b_off + batch * p.b_batch;
    if row0 >= p.m || col >= p.n {
        return;
    }
    var lo: array<vec4<f32>, TM>;
    var hi: array<vec4<f32>, TM>;
    for (var i = 0u; i < TM; i++) {
        lo[i] = vec4<f32>(0.0);
        hi[i] = vec4<f32>(0.0);
    }
    let full = row0 + TM <= p.m && col + 8u <= p.n;
    if full {
        for (var kk = 0u; kk < p.k; kk++) {
            let b0 = b_vec(bb, kk, col);
            let b1 = b_vec(bb, kk, col + 4u);
            for (var i = 0u; i < TM; i++) {
                let av = vec4<f32>(a_at(ab, row0 + i, kk));
                lo[i] = fma(av, b0, lo[i]);
                hi[i] = fma(av, b1, hi[i]);
            }
        }
    } else {
        let cols = min(8u, p.n - col);
        let rows = min(TM, p.m - row0);
        for (var kk = 0u; kk < p.k; kk++) {
            var b0 = vec4<f32>(0.0);
            var b1 = vec4<f32>(0.0);
            for (var j = 0u; j < cols; j++) {
                let v = b_at(bb, kk, col + j);
                if j < 4u {
                    b0[j] = v;
                } else {
                    b1[j - 4u] = v;
                }
            }
            for (var i = 0u; i < rows; i++) {
                let av = vec4<f32>(a_at(ab, row0 + i, kk));
                lo[i] = fma(av, b0, lo[i]);
                hi[i] = fma(av, b1, hi[i]);
            }
        }
    }
    let cb = p.c_off + batch * p.c_batch;
    for (var i = 0u; i < TM; i++) {
        let row = row0 + i;
        if row >= p.m {
            break;
        }
        for (var j = 0u; j < 8u; j++) {
            let cj = col + j;
            if cj < p.n {
                var bv = 0.0;
                if HAS_BIAS {
                    bv = bias[p.bias_off + select(cj, row, BIAS_ROWS)];
                }
                let v = select(hi[i][j & 3u], lo[i][j & 3u], j < 4u);
                c[cb + row * p.ldc + cj] = activate(p.alpha * v + bv);
            }
        }
    }
}

// ---------------------------------------------------------------------------
// wide: one block of 16 rows of A (a uniform window) times all of B.

// 16 columns of one row of C.
struct Cols16 {
    v0: vec4<f32>,
    v1: vec4<f32>,
    v2: vec4<f32>,
    v3: vec4<f32>,
}

fn row_fma(c: Cols16, a: f32, b: Cols16) -> Cols16 {
    let s = vec4<f32>(a);
    return Cols16(fma(s, b.v0, c.v0), fma(s, b.v1, c.v1), fma(s, b.v2, c.v2), fma(s, b.v3, c.v3));
}

// Four steps of k for one row: a holds A[row, kk..kk+3], b0..b3 rows kk..kk+3 of B.
fn row_fma4(c: Cols16, a: vec4<f32>, b0: Cols16, b1: Cols16, b2: Cols16, b3: Cols16) -> Cols16 {
    return row_fma(row_fma(row_fma(row_fma(c, a.x, b0), a.y, b1), a.z, b2), a.w, b3);
}

// Columns col..col+3 of row kk of op(B). Columns past n repeat a valid one
// (their sums are never stored).
fn b_quad(bb: u32, kk: u32, col: u32) -> vec4<f32> {
    if B_VEC4 {
        return b[(bb + kk * p.ldb + min(col, p.n - 4u)) >> 2u];
    }
    let last = p.n - 1u;
    return vec4<f32>(b_at(bb, kk, min(col, last)), b_at(bb, kk, min(col + 1u, last)),
                     b_at(bb, kk, min(col + 2u, last)), b_at(bb, kk, min(col + 3u, last)));
}

// The epilogue loops have bounds from the parameters, so the compiler keeps
// them as loops: unrolled, 256 copies of the activation (GELU's erf) make
// pipeline creation take tens of seconds on CPU drivers.

// The partial sums of the block so far (rows past m stay zero).
fn tile_load(cb: u32, col: u32, tile: ptr<function, array<array<vec4<f32>, 4>, 16>>) {
    let end = min(col + 16u, p.n);
    for (var r = 0u; r < p.m; r++) {
        for (var cj = col; cj < end; cj++) {
            (*tile)[r][(cj - col) >> 2u][(cj - col) & 3u] = c[cb + r * p.ldc + cj];
        }
    }
}

fn tile_store(cb: u32, col: u32, tile: ptr<function, array<array<vec4<f32>, 4>, 16>>) {
    let end = min(col + 16u, p.n);
    let last = (p.flags & 2u) != 0u;
    for (var r = 0u; r < p.m; r++) {
        for (var cj = col; cj < end; cj++) {
            var x = (*tile)[r][(cj - col) >> 2u][(cj - col) & 3u];
            if last {
                var bv = 0.0;
                if HAS_BIAS {
                    bv = bias[p.bias_off + select(cj, r, BIAS_ROWS)];
                }
                x = activate(p.alpha * x + bv);
            }
            c[cb + r * p.ldc + cj] = x;
        }
    }
}

// A[r, kk..kk+3] of the block (kk a multiple of 4).
fn a_row4(r: u32, kk: u32) -> vec4<f32> {
    if A_ROWS {
        return aw[p.a_off + r * p.lda + (kk >> 2u)];
    }
    let q = (r >> 2u) * p.kc + kk;
    let i = r & 3u;
    return vec4<f32>(aw[q][i], aw[q + 1u][i], aw[q + 2u][i], aw[q + 3u][i]);
}

fn b_row16(bb: u32, kk: u32, col: u32) -> Cols16 {
    return Cols16(b_quad(bb, kk, col), b_quad(bb, kk, col + 4u), b_quad(bb, kk, col + 8u), b_quad(bb, kk, col + 12u));
}

fn cols16(t: array<vec4<f32>, 4>) -> Cols16 {
    return Cols16(t[0], t[1], t[2], t[3]);
}

fn quad(r: Cols16) -> array<vec4<f32>, 4> {
    return array<vec4<f32>, 4>(r.v0, r.v1, r.v2, r.v3);
}

// Rows of the block past m are zeros in the packing and are not stored.
// One workgroup is one SIMD group on CPU drivers, so the 128 columns of a
// workgroup stay a uniform range.
@compute @workgroup_size(8)
fn wide(@builtin(workgroup_id) wg: vec3<u32>, @builtin(local_invocation_index) lid: u32) {
    let col = (wg.x * 8u + lid) * 16u;
    let bb = p.b_off + wg.z * p.b_batch;
    let cb = p.c_off + wg.z * p.c_batch;
    var tile: array<array<vec4<f32>, 4>, 16>;
    if (p.flags & 1u) != 0u {
        tile_load(cb, col, &tile);
    }
    var r0 = cols16(tile[0]);
    var r1 = cols16(tile[1]);
    var r2 = cols16(tile[2]);
    var r3 = cols16(tile[3]);
    var r4 = cols16(tile[4]);
    var r5 = cols16(tile[5]);
    var r6 = cols16(tile[6]);
    var r7 = cols16(tile[7]);
    var r8 = cols16(tile[8]);
    var r9 = cols16(tile[9]);
    var r10 = cols16(tile[10]);
    var r11 = cols16(tile[11]);
    var r12 = cols16(tile[12]);
    var r13 = cols16(tile[13]);
    var r14 = cols16(tile[14]);
    var r15 = cols16(tile[15]);
    // Four steps of k per iteration: CPU drivers blend every loop-carried
    // value with the execution mask once per iteration, so this quarters the
    // blends of the 256 accumulators. The order of the sums stays k ascending.
    let k4 = p.k & ~3u;
    var kk = 0u;
    for (; kk < k4; kk += 4u) {
        let b0 = b_row16(bb, kk, col);
        let b1 = b_row16(bb, kk + 1u, col);
        let b2 = b_row16(bb, kk + 2u, col);
        let b3 = b_row16(bb, kk + 3u, col);
        r0 = row_fma4(r0, a_row4(0u, kk), b0, b1, b2, b3);
        r1 = row_fma4(r1, a_row4(1u, kk), b0, b1, b2, b3);
        r2 = row_fma4(r2, a_row4(2u, kk), b0, b1, b2, b3);
        r3 = row_fma4(r3, a_row4(3u, kk), b0, b1, b2, b3);
        r4 = row_fma4(r4, a_row4(4u, kk), b0, b1, b2, b3);
        r5 = row_fma4(r5, a_row4(5u, kk), b0, b1, b2, b3);
        r6 = row_fma4(r6, a_row4(6u, kk), b0, b1, b2, b3);
        r7 = row_fma4(r7, a_row4(7u, kk), b0, b1, b2, b3);
        r8 = row_fma4(r8, a_row4(8u, kk), b0, b1, b2, b3);
        r9 = row_fma4(r9, a_row4(9u, kk), b0, b1, b2, b3);
        r10 = row_fma4(r10, a_row4(10u, kk), b0, b1, b2, b3);
        r11 = row_fma4(r11, a_row4(11u, kk), b0, b1, b2, b3);
        r12 = row_fma4(r12, a_row4(12u, kk), b0, b1, b2, b3);
        r13 = row_fma4(r13, a_row4(13u, kk), b0, b1, b2, b3);
        r14 = row_fma4(r14, a_row4(14u, kk), b0, b1, b2, b3);
        r15 = row_fma4(r15, a_row4(15u, kk), b0, b1, b2, b3);
    }
    // The k tail: only the blocked layout has one (A_ROWS needs k % 4 == 0).
    for (; kk < p.k; kk++) {
        let b = b_row16(bb, kk, col);
        let a0 = aw[kk];
        let a1 = aw[p.kc + kk];
        let a2 = aw[2u * p.kc + kk];
        let a3 = aw[3u * p.kc + kk];
        r0 = row_fma(r0, a0.x, b);
        r1 = row_fma(r1, a0.y, b);
        r2 = row_fma(r2, a0.z, b);
        r3 = row_fma(r3, a0.w, b);
        r4 = row_fma(r4, a1.x, b);
        r5 = row_fma(r5, a1.y, b);
        r6 = row_fma(r6, a1.z, b);
        r7 = row_fma(r7, a1.w, b);
        r8 = row_fma(r8, a2.x, b);
        r9 = row_fma(r9, a2.y, b);
        r10 = row_fma(r10, a2.z, b);
        r11 = row_fma(r11, a2.w, b);
        r12 = row_fma(r12, a3.x, b);
        r13 = row_fma(r13, a3.y, b);
        r14 = row_fma(r14, a3.z, b);
        r15 = row_fma(r15, a3.w, b);
    }
    tile[0] = quad(r0);
    tile[1] = quad(r1);
    tile[2] = quad(r2);
    tile[3] = quad(r3);
    tile[4] = quad(r4);
    tile[5] = quad(r5);
    tile[6] = quad(r6);
    tile[7] = quad(r7);
    tile[8] = quad(r8);
    tile[9] = quad(r9);
    tile[10] = quad(r10);
    tile[11] = quad(r11);
    tile[12] = quad(r12);
    tile[13] = quad(r13);
    tile[14] = quad(r14);
    tile[15] = quad(r15);
    tile_store(cb, col, &tile);
}

// Packs op(A) (m×k, TRANS_A as in `main`) into the blocked layout of `wide`:
// block i (rows 16i..16i+15), chunk j (columns j·kc..) is the 16·kc floats at
// (i·chunks + j)·16·kc, vec4 q·kc + kk holding rows 16i+4q..+3 at column
// j·kc + kk; zeros past m and k. One invocation per vec4, written to `c`.
@compute @workgroup_size(WG_1D)
fn pack_blocks(@builtin(global_invocation_id) gid: vec3<u32>, @builtin(num_workgroups) nwg: vec3<u32>) {
    let idx = linear_index(gid, nwg);
    let per_window = 4u * p.kc;
    let blocks = (p.m + 15u) / 16u;
    if idx >= blocks * p.chunks * per_window {
        return;
    }
    let w = idx / per_window;
    let in_w = idx % per_window;
    let q = in_w / p.kc;
    let kk = (w % p.chunks) * p.kc + in_w % p.kc;
    let row = (w / p.chunks) * 16u + 4u * q;
    for (var j = 0u; j < 4u; j++) {
        var v = 0.0;
        if row + j < p.m && kk < p.k {
            v = a_at(p.a_off, row + j, kk);
        }
        c[p.c_off + 4u * idx + j] = v;
    }
}
