// Max and average pooling, NCHW, one output element per invocation. Global
// average pooling is average pooling with the kernel covering the input.

// 0 max, 1 average
override MODE: u32 = 0u;

// Params (group 0, binding 0) is generated from the Rust `Params` of src/ops/pool.rs.

@group(0) @binding(0) var<uniform> p: Params;
@group(0) @binding(1) var<storage, read> x: array<f32>;
@group(0) @binding(2) var<storage, read_write> out: array<f32>;

@compute @workgroup_size(WG_1D)
fn main(@builtin(global_invocation_id) gid: vec3<u32>, @builtin(num_workgroups) nwg: vec3<u32>) {
    let i = linear_index(gid, nwg);
    if i >= p.total {
        return;
    }
    let ox = i % p.ow;
    let oy = (i / p.ow) % p.oh;
    let plane = i / (p.ow * p.oh);
    let base = plane * p.h * p.w;
    var best = -3.402823466e38;
    var sum = 0.0;
    for (var ky = 0u; ky < p.kh; ky++) {
        let iy = i32(oy * p.sh + ky) - i32(p.ph);
        for (var kx = 0u; kx < p.kw; kx++) {
            let ix = i32(ox * p.sw + kx) - i32(p.pw);
            if iy >= 0 && iy < i32(p.h) && ix >= 0 && ix < i32(p.w) {
                let v = x[base + u32(iy) * p.w + u32(ix)];
                best = max(best, v);
                sum += v;
            }
        }
    }
    if MODE == 0u {
        out[i] = best;
    } else {
        // Padding counts (PyTorch's count_include_pad=True, what the model's
        // average pools use): divide by the window clipped to the padded input.
        let y0 = i32(oy * p.sh) - i32(p.ph);
        let x0 = i32(ox * p.sw) - i32(p.pw);
        let y1 = min(y0 + i32(p.kh), i32(p.h + p.ph));
        let x1 = min(x0 + i32(p.kw), i32(p.w + p.pw));
        let padded = u32((y1 - y0) * (x1 - x0));
        out[i] = sum / f32(padded);
    }
}
