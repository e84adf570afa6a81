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

@compute @workgroup_size(64)
fn main(@builtin(workgroup_id) wg: vec3<u32>, @builtin(local_invocation_index) lid: u32) {
    let col = (wg.x * WG + lid) * 4u;
    let row0 = wg.y * TM;
    let batch = wg.z;
    let ab = p.a_off + batch * p.a_batch;
    let bb = p.b_off + batch * p.b_batch;
    if row0 >= p.m || col >= p.n {
        return;
    }
    var acc: array<vec4<f32>, TM>;
    for (var i = 0u; i < TM; i++) {
        acc[i] = vec4<f32>(0.0);
    }
    let full = row0 + TM <= p.m && col + 4u <= p.n;
    if full {
        for (var kk = 0u; kk < p.k; kk++) {
            let bv = b_vec(bb, kk, col);
            for (var i = 0u; i < TM; i++) {
                acc[i] = fma(vec4<f32>(a_at(ab, row0 + i, kk)), bv, acc[i]);
            }
        }
    } else {
        let cols = min(4u, p.n - col);
        let rows = min(TM, p.m - row0);
        for (var kk = 0u; kk < p.k; kk++) {
            var bv = vec4<f32>(0.0);
            for (var j = 0u; j < cols; j++) {
                bv[j] = b_at(bb, kk, col + j);
            }
            for (var i = 0u; i < rows; i++) {
                acc[i] = fma(vec4<f32>(a_at(ab, row0 + i, kk)), bv, acc[i]);
            }
        }
    }
    var bvec = vec4<f32>(0.0);
    if HAS_BIAS && !BIAS_ROWS {
        for (var j = 0u; j < 4u; j++) {
            if col + j < p.n {
                bvec[j] = bias[p.bias_off + col + j];
            }
        }
    }
    let cb = p.c_off + batch * p.c_batch;
    for (var i = 0u; i < TM; i++) {
        let row = row0 + i;
        if row < p.m {
            var bv = bvec;
            if HAS_BIAS && BIAS_ROWS {
                bv = vec4<f32>(bias[p.bias_off + row]);
            }
            for (var j = 0u; j < 4u; j++) {
                if col + j < p.n {
                    c[cb + row * p.ldc + col + j] = activate(p.alpha * acc[i][j] + bv[j]);
                }
            }
        }
    }
}
