// Shared by the CPU drivers' kernels (conv_bcast.wgsl, matmul_bcast.wgsl).
// A SIMD CPU driver runs a workgroup of 8 invocations as one 8-wide group and
// cannot tell a load that is the same for every lane from one that is not:
// each costs eight. So every lane loads different data, and the values all
// lanes need (weights, rows of the left operand) are handed round by
// subgroupBroadcast.

// The epilogue (bias, residual, activation) comes in Params.flags, set by
// `ops::epilogue_flags`, not as override constants: one compiled variant
// serves every layer, and a CPU driver spends about a second on each. A
// branch no lane takes is skipped, so the switches cost nothing per element.
// The driver unrolls every loop over the tile's rows (they index Acc): what
// is the same for all rows is loaded or decided once, outside them.
const EPI_BIAS: u32 = 8u;
const EPI_RES: u32 = 16u;
// The bias is indexed by row (output channel) instead of column.
const EPI_BIAS_ROWS: u32 = 32u;

fn epi_act(flags: u32) -> u32 {
    return (flags >> 8u) & 3u;
}

// Lane r % 8's vals[r / 8], for row r of the tile: each lane loads the rows
// of its own index (one gather per group of eight rows, not one per row).
fn lane_row(vals: array<f32, GROUPS>, r: u32) -> f32 {
    return subgroupShuffle(vals[r / 8u], r % 8u);
}

// 8·GROUPS rows (output channels) of four columns (pixels) per lane
// (GROUPS, the most groups of eight a kernel's RL takes, is the kernel's).
alias Acc = array<vec4<f32>, 8u * GROUPS>;

// Rows c..c+7 over four steps of the sum: lane l's vec4 w holds row c + l's
// four weights, a0..a3 each lane's own values of the four steps. The lane
// numbers must be constants: each broadcast is one register shuffle.
fn fma4(acc: ptr<function, Acc>, c: u32, w: vec4<f32>, a0: vec4<f32>, a1: vec4<f32>, a2: vec4<f32>, a3: vec4<f32>) {
    (*acc)[c] = fma(vec4(subgroupBroadcast(w.w, 0u)), a3, fma(vec4(subgroupBroadcast(w.z, 0u)), a2, fma(vec4(subgroupBroadcast(w.y, 0u)), a1, fma(vec4(subgroupBroadcast(w.x, 0u)), a0, (*acc)[c]))));
    (*acc)[c + 1u] = fma(vec4(subgroupBroadcast(w.w, 1u)), a3, fma(vec4(subgroupBroadcast(w.z, 1u)), a2, fma(vec4(subgroupBroadcast(w.y, 1u)), a1, fma(vec4(subgroupBroadcast(w.x, 1u)), a0, (*acc)[c + 1u]))));
    (*acc)[c + 2u] = fma(vec4(subgroupBroadcast(w.w, 2u)), a3, fma(vec4(subgroupBroadcast(w.z, 2u)), a2, fma(vec4(subgroupBroadcast(w.y, 2u)), a1, fma(vec4(subgroupBroadcast(w.x, 2u)), a0, (*acc)[c + 2u]))));
    (*acc)[c + 3u] = fma(vec4(subgroupBroadcast(w.w, 3u)), a3, fma(vec4(subgroupBroadcast(w.z, 3u)), a2, fma(vec4(subgroupBroadcast(w.y, 3u)), a1, fma(vec4(subgroupBroadcast(w.x, 3u)), a0, (*acc)[c + 3u]))));
    (*acc)[c + 4u] = fma(vec4(subgroupBroadcast(w.w, 4u)), a3, fma(vec4(subgroupBroadcast(w.z, 4u)), a2, fma(vec4(subgroupBroadcast(w.y, 4u)), a1, fma(vec4(subgroupBroadcast(w.x, 4u)), a0, (*acc)[c + 4u]))));
    (*acc)[c + 5u] = fma(vec4(subgroupBroadcast(w.w, 5u)), a3, fma(vec4(subgroupBroadcast(w.z, 5u)), a2, fma(vec4(subgroupBroadcast(w.y, 5u)), a1, fma(vec4(subgroupBroadcast(w.x, 5u)), a0, (*acc)[c + 5u]))));
    (*acc)[c + 6u] = fma(vec4(subgroupBroadcast(w.w, 6u)), a3, fma(vec4(subgroupBroadcast(w.z, 6u)), a2, fma(vec4(subgroupBroadcast(w.y, 6u)), a1, fma(vec4(subgroupBroadcast(w.x, 6u)), a0, (*acc)[c + 6u]))));
    (*acc)[c + 7u] = fma(vec4(subgroupBroadcast(w.w, 7u)), a3, fma(vec4(subgroupBroadcast(w.z, 7u)), a2, fma(vec4(subgroupBroadcast(w.y, 7u)), a1, fma(vec4(subgroupBroadcast(w.x, 7u)), a0, (*acc)[c + 7u]))));
}

