// Direct 2-D convolution, NCHW, any kernel size, stride, padding, dilation and
// groups, with fused bias, residual add and activation:
//   out = act(conv(x, w) + bias + res)
//
// Each invocation computes TCO output channels at 4 consecutive output pixels.
// The channel block is uniform over the workgroup, so weight loads are uniform
// (scalar on SIMD CPU drivers); only the input loads differ per lane.

override HAS_BIAS: bool = false;
override HAS_RES: bool = false;

const TCO: u32 = 8u;
const WG: u32 = 64u;
const PX: u32 = 4u;

struct Params {
    cin: u32,
    h: u32,
    w: u32,
    cout: u32,
    oh: u32,
    ow: u32,
    kh: u32,
    kw: u32,
    sh: u32,
    sw: u32,
    ph: u32,
    pw: u32,
    dh: u32,
    dw: u32,
    groups: u32,
    co_blocks: u32,
    // Element offsets of the first batch inside each binding (windows of
    // tensors larger than one binding start at an aligned byte offset).
    x_off: u32,
    res_off: u32,
    out_off: u32,
    _pad: u32,
}

@group(0) @binding(0) var<uniform> p: Params;
@group(0) @binding(1) var<storage, read> x: array<f32>;
@group(0) @binding(2) var<storage, read> wt: array<f32>;
@group(0) @binding(3) var<storage, read> bias: array<f32>;
@group(0) @binding(4) var<storage, read> res: array<f32>;
@group(0) @binding(5) var<storage, read_write> out: array<f32>;

@compute @workgroup_size(64)
fn main(@builtin(workgroup_id) wg: vec3<u32>, @builtin(local_invocation_index) lid: u32) {
    let n = wg.z;
    let cin_g = p.cin / p.groups;
    let cout_g = p.cout / p.groups;
    let g = wg.y / p.co_blocks;
    let co0 = g * cout_g + (wg.y % p.co_blocks) * TCO;
    let co_end = min(co0 + TCO, (g + 1u) * cout_g);
    let npx = p.oh * p.ow;
    let px0 = (wg.x * WG + lid) * PX;

    // Input origin of each of the lane's pixels (signed: padding reaches below 0).
    var iy0: array<i32, PX>;
    var ix0: array<i32, PX>;
    var live: array<bool, PX>;
    for (var j = 0u; j < PX; j++) {
        let q = min(px0 + j, npx - 1u);
        live[j] = px0 + j < npx;
        iy0[j] = i32((q / p.ow) * p.sh) - i32(p.ph);
        ix0[j] = i32((q % p.ow) * p.sw) - i32(p.pw);
    }

    var acc: array<vec4<f32>, TCO>;
    for (var i = 0u; i < TCO; i++) {
        acc[i] = vec4<f32>(0.0);
    }
    let ksz = p.kh * p.kw;
    let wstride = cin_g * ksz;
    for (var ci = 0u; ci < cin_g; ci++) {
        let xbase = p.x_off + (n * p.cin + g * cin_g + ci) * p.h * p.w;
        for (var ky = 0u; ky < p.kh; ky++) {
            for (var kx = 0u; kx < p.kw; kx++) {
                var xv = vec4<f32>(0.0);
                for (var j = 0u; j < PX; j++) {
                    let iy = iy0[j] + i32(ky * p.dh);
                    let ix = ix0[j] + i32(kx * p.dw);
                    let inside = iy >= 0 && iy < i32(p.h) && ix >= 0 && ix < i32(p.w);
                    let idx = xbase + u32(clamp(iy, 0, i32(p.h) - 1)) * p.w + u32(clamp(ix, 0, i32(p.w) - 1));
                    xv[j] = select(0.0, x[idx], inside);
                }
                let widx = ci * ksz + ky * p.kw + kx;
                for (var i = 0u; i < TCO; i++) {
                    let co = min(co0 + i, p.cout - 1u);
                    acc[i] = fma(vec4<f32>(wt[co * wstride + widx]), xv, acc[i]);
                }
            }
        }
    }

    for (var i = 0u; i < TCO; i++) {
        let co = co0 + i;
        if co >= co_end {
            break;
        }
        var b = 0.0;
        if HAS_BIAS {
            b = bias[co];
        }
        for (var j = 0u; j < PX; j++) {
            if live[j] {
                let o = (n * p.cout + co) * npx + px0 + j;
                var v = acc[i][j] + b;
                if HAS_RES {
                    v += res[p.res_off + o];
                }
                out[p.out_off + o] = activate(v);
            }
        }
    }
}
