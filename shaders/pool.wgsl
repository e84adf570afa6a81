// Max and average pooling, NCHW, one output element per invocation. Global
// average pooling is average pooling with the kernel covering the input.
//
// The grid is the output itself (x: columns, y: rows, z: planes from
// p.plane0), so no invocation divides its index: CPU drivers run integer
// division one lane at a time.

// 0 max, 1 average
override MODE: u32 = 0u;

// Params (group 0, binding 0) is generated from the Rust `Params` of src/ops/pool.rs.

@group(0) @binding(0) var<uniform> p: Params;
@group(0) @binding(1) var<storage, read> x: array<f32>;
@group(0) @binding(2) var<storage, read_write> out: array<f32>;

@compute @workgroup_size(WG_ROW)
fn main(@builtin(global_invocation_id) gid: vec3<u32>) {
    let ox = gid.x;
    let oy = gid.y;
    if ox >= p.ow {
        return;
    }
    let plane = p.plane0 + gid.z;
    let base = plane * p.h * p.w;
    let y0 = i32(oy * p.sh) - i32(p.ph);
    let x0 = i32(ox * p.sw) - i32(p.pw);
    var best = -3.402823466e38;
    var sum = 0.0;
    // Taps outside the input read a clamped element and are then dropped:
    // the same loads for every lane, no branch per tap.
    for (var ky = 0u; ky < p.kh; ky++) {
        let iy = y0 + i32(ky);
        let row = base + u32(clamp(iy, 0, i32(p.h) - 1)) * p.w;
        let y_in = iy >= 0 && iy < i32(p.h);
        for (var kx = 0u; kx < p.kw; kx++) {
            let ix = x0 + i32(kx);
            let v = x[row + u32(clamp(ix, 0, i32(p.w) - 1))];
            let inside = y_in && ix >= 0 && ix < i32(p.w);
            best = select(best, max(best, v), inside);
            sum += select(0.0, v, inside);
        }
    }
    let i = (plane * p.oh + oy) * p.ow + ox;
    if MODE == 0u {
        out[i] = best;
    } else {
        // Padding counts (PyTorch's count_include_pad=True, what the model's
        // average pools use): divide by the window clipped to the padded input.
        let y1 = min(y0 + i32(p.kh), i32(p.h + p.ph));
        let x1 = min(x0 + i32(p.kw), i32(p.w + p.pw));
        let padded = u32((y1 - y0) * (x1 - x0));
        out[i] = sum / f32(padded);
    }
}

// `stem`: ResNet's max pool (3×3, stride 2, padding 1) where input and output
// rows are whole vec4s (widths 2·ow, ow a multiple of 4). Each invocation
// takes four output pixels from three vec4s per input row: 9 loads and one
// store for four outputs rather than 36 and four (CPU drivers load and store
// lane by lane). Rows outside the input are skipped (the grid's y is the
// output row, the same for the whole workgroup).
@group(0) @binding(1) var<storage, read> x4: array<vec4<f32>>;
@group(0) @binding(2) var<storage, read_write> out4: array<vec4<f32>>;

fn max3(a: f32, b: f32, c: f32) -> f32 {
    return max(max(a, b), c);
}

@compute @workgroup_size(WG_ROW)
fn stem(@builtin(global_invocation_id) gid: vec3<u32>) {
    let q = gid.x;
    let oy = gid.y;
    if q >= p.ow / 4u {
        return;
    }
    let plane = p.plane0 + gid.z;
    let w4 = p.w / 4u;
    let none = vec4<f32>(-3.402823466e38);
    var best = none;
    for (var ky = 0u; ky < 3u; ky++) {
        let iy = i32(oy * 2u + ky) - 1;
        if iy < 0 || iy >= i32(p.h) {
            continue;
        }
        // Input columns 8q - 4 .. 8q + 7; output j covers 8q - 1 + 2j .. + 2.
        let row = (plane * p.h + u32(iy)) * w4 + 2u * q;
        let a = select(none, x4[max(row, 1u) - 1u], q > 0u);
        let b = x4[row];
        let c = x4[row + 1u];
        best = max(best, vec4(max3(a.w, b.x, b.y), max3(b.y, b.z, b.w), max3(b.w, c.x, c.y), max3(c.y, c.z, c.w)));
    }
    out4[(plane * p.oh + oy) * (p.ow / 4u) + q] = best;
}
