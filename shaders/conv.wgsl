// Direct 2-D convolution, NCHW, any kernel size, stride, padding, dilation and
// groups, with fused bias, residual add and activation:
//   out = act(conv(x, w) + bias + res)
//
// Each invocation computes TCO output channels at 8 consecutive output pixels
// of one row. The channel block is uniform over the workgroup, so weight loads
// are uniform; they come through a uniform-buffer window (one per dispatch),
// which CPU drivers load far more cheaply than uniform storage reads. Input
// loads differ per lane and dominate, so for stride-1, undilated 3-wide
// kernels one row segment of 10 inputs feeds the three taps of a kernel row.
// With dilation d such a lane takes every d-th output pixel, so its segment
// is every d-th input and still feeds all three taps.
//
// A dispatch covers the channel blocks [blk0, blk0 + groups in y) over input
// channels [ci0, ci1): the weights a window holds. When one block's weights
// exceed a window, its input channels are split over dispatches that continue
// from the partial sums in `out`, in the same summation order.

override HAS_BIAS: bool = false;
override HAS_RES: bool = false;
// CPU tuning: weights through uniform windows, one SIMD group (8 lanes) per
// workgroup. GPU tuning: weights from storage, one dispatch for all blocks,
// 64 lanes per workgroup.
override UNIFORM_WEIGHTS: bool = true;
override WG: u32 = 8u;

const TCO: u32 = 8u;
const PX: u32 = 8u;

// Params (group 0, binding 0) is generated from the Rust `Params` of src/ops/conv.rs.

@group(0) @binding(0) var<uniform> p: Params;
@group(0) @binding(1) var<storage, read> x: array<vec4<f32>>;
// One window of the packed weights: vec4 blk·w_stride + 2·(ci·ksz + tap) + h
// (less w_base) holds output channels 8·blk + 4h .. + 3 of one tap (see
// ConvWeights in conv.rs), so a uniform load fetches four weights.
@group(0) @binding(2) var<uniform> wt: array<vec4<f32>, 4096>;
// All the packed weights (GPU tuning; w_base is then 0).
@group(0) @binding(6) var<storage, read> ws: array<vec4<f32>>;

fn w_at(i: u32) -> vec4<f32> {
    if UNIFORM_WEIGHTS {
        return wt[i];
    }
    return ws[i];
}
@group(0) @binding(3) var<storage, read> bias: array<f32>;
@group(0) @binding(4) var<storage, read> res: array<f32>;
@group(0) @binding(5) var<storage, read_write> out: array<f32>;

fn load_x(base: u32, iy: i32, ix: i32) -> f32 {
    let inside = iy >= 0 && iy < i32(p.h) && ix >= 0 && ix < i32(p.w);
    let idx = base + u32(clamp(iy, 0, i32(p.h) - 1)) * p.w + u32(clamp(ix, 0, i32(p.w) - 1));
    return select(0.0, x[idx >> 2u][idx & 3u], inside);
}

// One tap into the lane's accumulators: weights w0 (channels 0-3), w1 (4-7)
// times the inputs of pixels 0-3 (a) and 4-7 (b).
fn tap(lo: ptr<function, array<vec4<f32>, TCO>>, hi: ptr<function, array<vec4<f32>, TCO>>, w0: vec4<f32>, w1: vec4<f32>, a: vec4<f32>, b: vec4<f32>) {
    for (var i = 0u; i < 4u; i++) {
        (*lo)[i] = fma(vec4<f32>(w0[i]), a, (*lo)[i]);
        (*hi)[i] = fma(vec4<f32>(w0[i]), b, (*hi)[i]);
        (*lo)[i + 4u] = fma(vec4<f32>(w1[i]), a, (*lo)[i + 4u]);
        (*hi)[i + 4u] = fma(vec4<f32>(w1[i]), b, (*hi)[i + 4u]);
    }
}

@compute @workgroup_size(WG)
fn main(@builtin(workgroup_id) wg: vec3<u32>, @builtin(local_invocation_index) lid: u32) {
    let n = wg.z;
    let cin_g = p.cin / p.groups;
    let cout_g = p.cout / p.groups;
    let blk = p.blk0 + wg.y;
    let g = blk / p.co_blocks;
    let co0 = g * cout_g + (blk % p.co_blocks) * TCO;
    let co_end = min(co0 + TCO, (g + 1u) * cout_g);
    // Uniform: lets the compiler keep one code path per dispatch.
    let segment = p.sw == 1u && p.kw == 3u && (p.dw == 1u || (p.flags & 4u) != 0u);
    // Lane tile: output row oy, columns ox0 + j·pstep for j < 8; tiles of a
    // row come in runs of pstep that interleave over 8·pstep columns.
    let pstep = select(1u, p.dw, segment);
    let chunks = (p.ow + PX * pstep - 1u) / (PX * pstep) * pstep;
    let tile = min(wg.x * WG + lid, p.oh * chunks - 1u);
    let live_tile = wg.x * WG + lid < p.oh * chunks;
    let oy = tile / chunks;
    let t = tile % chunks;
    let ox0 = (t / pstep) * PX * pstep + t % pstep;
    let iy0 = i32(oy * p.sh) - i32(p.ph);
    let ix0 = i32(ox0 * p.sw) - i32(p.pw);

    var lo: array<vec4<f32>, TCO>;
    var hi: array<vec4<f32>, TCO>;
    for (var i = 0u; i < TCO; i++) {
        lo[i] = vec4<f32>(0.0);
        hi[i] = vec4<f32>(0.0);
    }
    let ksz = p.kh * p.kw;
    // Window index of the block's first weight pair; wraps below the window
    // start, which only input channels past ci0 bring back into range.
    let wblk = blk * p.w_stride - p.w_base;
    let npx = p.oh * p.ow;
    if (p.flags & 1u) != 0u && live_tile {
        for (var i = 0u; i < TCO; i++) {
            let co = co0 + i;
            if co >= co_end {
                break;
            }
            for (var j = 0u; j < PX; j++) {
                if ox0 + j * pstep < p.ow {
                    let v = out[p.out_off + (n * p.cout + co) * npx + oy * p.ow + ox0 + j * pstep];
                    if j < 4u {
                        lo[i][j] = v;
                    } else {
                        hi[i][j - 4u] = v;
                    }
                }
            }
        }
    }
    // 1×1, stride 1, no padding, rows of whole vec4s: two aligned vec4 loads
    // per input channel.
    let pointwise = p.kh == 1u && p.kw == 1u && p.sh == 1u && p.sw == 1u && p.ph == 0u && p.pw == 0u
        && p.w % 4u == 0u && p.x_off % 4u == 0u;
    // Stride 2, undilated, 3 or 7 wide (ResNet stems and downsampling): one
    // row segment of 17 or 21 inputs feeds every tap of a kernel row.
    let strided = p.sw == 2u && p.dw == 1u && (p.kw == 3u || p.kw == 7u);
    for (var ci = p.ci0; ci < p.ci1; ci++) {
        let xbase = p.x_off + (n * p.cin + g * cin_g + ci) * p.h * p.w;
        for (var ky = 0u; ky < p.kh; ky++) {
            let iy = iy0 + i32(ky * p.dh);
            let wrow = wblk + (ci * ksz + ky * p.kw) * 2u;
            if pointwise {
                // ox0 is a multiple of 8 and w of 4: the lane's 8 inputs are
                // two whole vec4s, inside the row up to its end.
                let q = (xbase + u32(iy) * p.w + u32(ix0)) >> 2u;
                let rowend = (xbase + u32(iy) * p.w + p.w) >> 2u;
                let a = x[q];
                let b = select(vec4<f32>(0.0), x[min(q + 1u, rowend - 1u)], q + 1u < rowend);
                let w0 = w_at(wrow);
                let w1 = w_at(wrow + 1u);
                for (var i = 0u; i < 4u; i++) {
                    lo[i] = fma(vec4<f32>(w0[i]), a, lo[i]);
                    hi[i] = fma(vec4<f32>(w0[i]), b, hi[i]);
                    lo[i + 4u] = fma(vec4<f32>(w1[i]), a, lo[i + 4u]);
                    hi[i + 4u] = fma(vec4<f32>(w1[i]), b, hi[i + 4u]);
                }
            } else if segment {
                // Constant trip counts: unrolled, so `seg` lives in registers.
                var seg: array<f32, 10>;
                for (var j = 0u; j < 10u; j++) {
                    seg[j] = load_x(xbase, iy, ix0 + i32(j * pstep));
                }
                // The three taps written out: indices into `seg` must be
                // constants, or the array is demoted to memory.
                let a0 = vec4<f32>(seg[0], seg[1], seg[2], seg[3]);
                let b0 = vec4<f32>(seg[4], seg[5], seg[6], seg[7]);
                let a1 = vec4<f32>(seg[1], seg[2], seg[3], seg[4]);
                let b1 = vec4<f32>(seg[5], seg[6], seg[7], seg[8]);
                let a2 = vec4<f32>(seg[2], seg[3], seg[4], seg[5]);
                let b2 = vec4<f32>(seg[6], seg[7], seg[8], seg[9]);
                let w00 = w_at(wrow);
                let w01 = w_at(wrow + 2u);
                let w02 = w_at(wrow + 4u);
                let w10 = w_at(wrow + 1u);
                let w11 = w_at(wrow + 3u);
                let w12 = w_at(wrow + 5u);
                for (var i = 0u; i < 4u; i++) {
                    let u0 = vec4<f32>(w00[i]);
                    let u1 = vec4<f32>(w01[i]);
                    let u2 = vec4<f32>(w02[i]);
                    lo[i] = fma(u2, a2, fma(u1, a1, fma(u0, a0, lo[i])));
                    hi[i] = fma(u2, b2, fma(u1, b1, fma(u0, b0, hi[i])));
                    let v0 = vec4<f32>(w10[i]);
                    let v1 = vec4<f32>(w11[i]);
                    let v2 = vec4<f32>(w12[i]);
                    lo[i + 4u] = fma(v2, a2, fma(v1, a1, fma(v0, a0, lo[i + 4u])));
                    hi[i + 4u] = fma(v2, b2, fma(v1, b1, fma(v0, b0, hi[i + 4u])));
                }
            } else if strided {
                // Inputs 17..20 only feed taps 3..6 of a 7-wide kernel.
                var seg: array<f32, 21>;
                for (var j = 0u; j < 17u; j++) {
                    seg[j] = load_x(xbase, iy, ix0 + i32(j));
                }
                tap(&lo, &hi, w_at(wrow), w_at(wrow + 1u), vec4<f32>(seg[0], seg[2], seg[4], seg[6]), vec4<f32>(seg[8], seg[10], seg[12], seg[14]));
                tap(&lo, &hi, w_at(wrow + 2u), w_at(wrow + 3u), vec4<f32>(seg[1], seg[3], seg[5], seg[7]), vec4<f32>(seg[9], seg[11], seg[13], seg[15]));
                tap(&lo, &hi, w_at(wrow + 4u), w_at(wrow + 5u), vec4<f32>(seg[2], seg[4], seg[6], seg[8]), vec4<f32>(seg[10], seg[12], seg[14], seg[16]));
                if p.kw == 7u {
                    for (var j = 17u; j < 21u; j++) {
                        seg[j] = load_x(xbase, iy, ix0 + i32(j));
                    }
                    tap(&lo, &hi, w_at(wrow + 6u), w_at(wrow + 7u), vec4<f32>(seg[3], seg[5], seg[7], seg[9]), vec4<f32>(seg[11], seg[13], seg[15], seg[17]));
                    tap(&lo, &hi, w_at(wrow + 8u), w_at(wrow + 9u), vec4<f32>(seg[4], seg[6], seg[8], seg[10]), vec4<f32>(seg[12], seg[14], seg[16], seg[18]));
                    tap(&lo, &hi, w_at(wrow + 10u), w_at(wrow + 11u), vec4<f32>(seg[5], seg[7], seg[9], seg[11]), vec4<f32>(seg[13], seg[15], seg[17], seg[19]));
                    tap(&lo, &hi, w_at(wrow + 12u), w_at(wrow + 13u), vec4<f32>(seg[6], seg[8], seg[10], seg[12]), vec4<f32>(seg[14], seg[16], seg[18], seg[20]));
                }
            } else {
                for (var kx = 0u; kx < p.kw; kx++) {
                    let ix = ix0 + i32(kx * p.dw);
                    let st = i32(p.sw);
                    let a = vec4<f32>(load_x(xbase, iy, ix), load_x(xbase, iy, ix + st), load_x(xbase, iy, ix + 2 * st), load_x(xbase, iy, ix + 3 * st));
                    let b = vec4<f32>(load_x(xbase, iy, ix + 4 * st), load_x(xbase, iy, ix + 5 * st), load_x(xbase, iy, ix + 6 * st), load_x(xbase, iy, ix + 7 * st));
                    let w0 = w_at(wrow + 2u * kx);
                    let w1 = w_at(wrow + 2u * kx + 1u);
                    for (var i = 0u; i < 4u; i++) {
                        lo[i] = fma(vec4<f32>(w0[i]), a, lo[i]);
                        hi[i] = fma(vec4<f32>(w0[i]), b, hi[i]);
                        lo[i + 4u] = fma(vec4<f32>(w1[i]), a, lo[i + 4u]);
                        hi[i + 4u] = fma(vec4<f32>(w1[i]), b, hi[i + 4u]);
                    }
                }
            }
        }
    }

    if !live_tile {
        return;
    }
    let last = (p.flags & 2u) != 0u;
    for (var i = 0u; i < TCO; i++) {
        let co = co0 + i;
        if co >= co_end {
            break;
        }
        var bv = 0.0;
        if HAS_BIAS {
            bv = bias[co];
        }
        for (var j = 0u; j < PX; j++) {
            if ox0 + j * pstep < p.ow {
                let o = (n * p.cout + co) * npx + oy * p.ow + ox0 + j * pstep;
                var v = select(hi[i][j & 3u], lo[i][j & 3u], j < 4u);
                if last {
                    v += bv;
                    if HAS_RES {
                        v += res[p.res_off + o];
                    }
                    v = activate(v);
                }
                out[p.out_off + o] = v;
            }
        }
    }
}
