// Batched C = alpha * op(A) * op(B) (+ bias over columns) (+ activation).
//
// Register blocking without shared memory: each invocation owns TM rows by 4
// columns of C. The rows of a workgroup are uniform across its invocations, so
// loads of A are uniform (one scalar load broadcast to every lane on SIMD CPU
// drivers) while each lane's four B values are contiguous. On lavapipe this
// beats shared-memory tiling, whose barriers serialise the lanes.

override TRANS_A: bool = false;
override TRANS_B: bool = false;
override HAS_BIAS: bool = false;
override A_PACKED: bool = false;
// Bias indexed by row (convolution channels) instead of column.
override BIAS_ROWS: bool = false;
// B untransposed with ldb, offsets and batch stride multiples of 4.
override B_VEC4: bool = false;

const TM: u32 = 8u;
const WG: u32 = 64u;

struct Params {
    m: u32,
    n: u32,
    k: u32,
    alpha: f32,
    lda: u32,
    ldb: u32,
    ldc: u32,
    a_batch: u32,
    b_batch: u32,
    c_batch: u32,
    a_off: u32,
    b_off: u32,
    c_off: u32,
    bias_off: u32,
}

@group(0) @binding(0) var<uniform> p: Params;
@group(0) @binding(1) var<storage, read> a: array<f32>;
@group(0) @binding(2) var<storage, read> b: array<vec4<f32>>;
@group(0) @binding(3) var<storage, read> bias: array<f32>;
@group(0) @binding(4) var<storage, read_write> c: array<f32>;
// A in the packed layout (A_PACKED): vec4 (r/4)·k + kk holds rows r..r+3 at
// column kk, so one uniform load fetches four rows. Bound to the same buffer
// as `a`.
@group(0) @binding(5) var<storage, read> a4: array<vec4<f32>>;

fn a_at(base: u32, row: u32, kk: u32) -> f32 {
    if A_PACKED {
        return a4[(row >> 2u) * p.k + kk][row & 3u];
    }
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
    if full && A_PACKED {
        let r4 = (row0 >> 2u) * p.k;
        for (var kk = 0u; kk < p.k; kk++) {
            let b0 = b_vec(bb, kk, col);
            let b1 = b_vec(bb, kk, col + 4u);
            let a0 = a4[r4 + kk];
            let a1 = a4[r4 + p.k + kk];
            for (var i = 0u; i < 4u; i++) {
                lo[i] = fma(vec4<f32>(a0[i]), b0, lo[i]);
                hi[i] = fma(vec4<f32>(a0[i]), b1, hi[i]);
                lo[i + 4u] = fma(vec4<f32>(a1[i]), b0, lo[i + 4u]);
                hi[i + 4u] = fma(vec4<f32>(a1[i]), b1, hi[i + 4u]);
            }
        }
    } else if full {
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
