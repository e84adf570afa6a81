// Deformable convolution v1/v2 (torchvision `deform_conv2d` semantics), first
// half: the deformable im2col. Each invocation fills one entry of the column
// matrix [cin·kh·kw, oh·ow] of one sample with the bilinear sample of its
// input channel at the tap's offset position. The convolution itself is then a
// matrix product of the weights with these columns.

override HAS_MASK: bool = false;

// Params (group 0, binding 0) is generated from the Rust `Params` of src/ops/deform_conv.rs.

@group(0) @binding(0) var<uniform> p: Params;
@group(0) @binding(1) var<storage, read> x: array<f32>;
@group(0) @binding(2) var<storage, read> offset: array<f32>;
@group(0) @binding(3) var<storage, read> mask: array<f32>;
@group(0) @binding(4) var<storage, read_write> cols: array<f32>;

fn at(base: u32, y: i32, xx: i32) -> f32 {
    let inside = y >= 0 && y < i32(p.h) && xx >= 0 && xx < i32(p.w);
    let idx = base + u32(clamp(y, 0, i32(p.h) - 1)) * p.w + u32(clamp(xx, 0, i32(p.w) - 1));
    return select(0.0, x[idx], inside);
}

// torchvision's rule: zero unless -1 < y < h and -1 < x < w, then each of the
// four corners counts only where it lies inside the image.
fn bilinear(base: u32, y: f32, xx: f32) -> f32 {
    if y <= -1.0 || y >= f32(p.h) || xx <= -1.0 || xx >= f32(p.w) {
        return 0.0;
    }
    let y0 = floor(y);
    let x0 = floor(xx);
    let ly = y - y0;
    let lx = xx - x0;
    let iy = i32(y0);
    let ix = i32(x0);
    return (1.0 - ly) * (1.0 - lx) * at(base, iy, ix) + (1.0 - ly) * lx * at(base, iy, ix + 1)
        + ly * (1.0 - lx) * at(base, iy + 1, ix) + ly * lx * at(base, iy + 1, ix + 1);
}

@compute @workgroup_size(WG_1D)
fn main(@builtin(global_invocation_id) gid: vec3<u32>, @builtin(num_workgroups) nwg: vec3<u32>) {
    let i = linear_index(gid, nwg);
    let npx = p.oh * p.ow;
    let ksz = p.kh * p.kw;
    if i >= p.cin * ksz * npx {
        return;
    }
    let pix = i % npx;
    let row = i / npx;
    let c = row / ksz;
    let k = row % ksz;
    let ky = k / p.kw;
    let kx = k % p.kw;
    let oy = pix / p.ow;
    let ox = pix % p.ow;
    let g = c / (p.cin / p.offset_groups);
    let obase = (p.n * p.offset_groups * 2u * ksz + g * 2u * ksz + 2u * k) * npx + pix;
    let dy = offset[obase];
    let dx = offset[obase + npx];
    let y = f32(oy * p.sh + ky * p.dh) - f32(p.ph) + dy;
    let xx = f32(ox * p.sw + kx * p.dw) - f32(p.pw) + dx;
    var v = bilinear((p.n * p.cin + c) * p.h * p.w, y, xx);
    if HAS_MASK {
        v *= mask[(p.n * p.offset_groups * ksz + g * ksz + k) * npx + pix];
    }
    cols[i] = v;
}
