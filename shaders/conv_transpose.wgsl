override HAS_BIAS: bool = false;
override HAS_RES: bool = false;

// Transposed convolution (the adjoint of conv2d), NCHW, weight layout
// [cin, cout/groups, kh, kw] as in PyTorch, with fused bias, residual and
// activation; one output element per invocation, gathering the inputs that
// reach it.
// Params (group 0, binding 0) is generated from the Rust `Params` of src/ops/conv_transpose.rs.

@group(0) @binding(0) var<uniform> tp: Params;
@group(0) @binding(1) var<storage, read> x: array<f32>;
@group(0) @binding(2) var<storage, read> wt: array<f32>;
@group(0) @binding(3) var<storage, read> bias: array<f32>;
@group(0) @binding(4) var<storage, read> res: array<f32>;
@group(0) @binding(5) var<storage, read_write> out: array<f32>;

@compute @workgroup_size(WG_1D)
fn main(@builtin(global_invocation_id) gid: vec3<u32>, @builtin(num_workgroups) nwg: vec3<u32>) {
    let i = linear_index(gid, nwg);
    if i >= tp.total {
        return;
    }
    let ox = i % tp.ow;
    let oy = (i / tp.ow) % tp.oh;
    let co = (i / (tp.ow * tp.oh)) % tp.cout;
    let n = i / (tp.ow * tp.oh * tp.cout);
    let cin_g = tp.cin / tp.groups;
    let cout_g = tp.cout / tp.groups;
    let g = co / cout_g;
    let cog = co % cout_g;
    var acc = 0.0;
    for (var ky = 0u; ky < tp.kh; ky++) {
        let ty = i32(oy + tp.ph) - i32(ky * tp.dh);
        if ty < 0 || ty % i32(tp.sh) != 0 {
            continue;
        }
        let iy = u32(ty) / tp.sh;
        if iy >= tp.h {
            continue;
        }
        for (var kx = 0u; kx < tp.kw; kx++) {
            let tx = i32(ox + tp.pw) - i32(kx * tp.dw);
            if tx < 0 || tx % i32(tp.sw) != 0 {
                continue;
            }
            let ix = u32(tx) / tp.sw;
            if ix >= tp.w {
                continue;
            }
            for (var c = 0u; c < cin_g; c++) {
                let ci = g * cin_g + c;
                acc = fma(x[((n * tp.cin + ci) * tp.h + iy) * tp.w + ix], wt[((ci * cout_g + cog) * tp.kh + ky) * tp.kw + kx], acc);
            }
        }
    }
    if HAS_BIAS {
        acc += bias[co];
    }
    if HAS_RES {
        acc += res[i];
    }
    out[i] = activate(acc);
}
