// Deformable convolution v1/v2 (torchvision `deform_conv2d` semantics), first
// half: the deformable im2col. It fills the column matrix [cin·kh·kw, oh·ow]
// of one sample with the bilinear sample of each input channel at the tap's
// offset position. The convolution itself is then a matrix product of the
// weights with these columns.
//
// An invocation takes one output pixel (x, y of the grid) and one tap of one
// offset group (z): it reads the offset and works out the four corners and
// their weights once, then samples every channel of the group there. The grid
// gives the coordinates, so nothing divides (CPU drivers run integer division
// one lane at a time).

override HAS_MASK: bool = false;

// Params (group 0, binding 0) is generated from the Rust `Params` of src/ops/deform_conv.rs.

@group(0) @binding(0) var<uniform> p: Params;
@group(0) @binding(1) var<storage, read> x: array<f32>;
@group(0) @binding(2) var<storage, read> offset: array<f32>;
@group(0) @binding(3) var<storage, read> mask: array<f32>;
@group(0) @binding(4) var<storage, read_write> cols: array<f32>;

@compute @workgroup_size(WG_ROW)
fn main(@builtin(global_invocation_id) gid: vec3<u32>) {
    let ox = gid.x;
    let oy = gid.y;
    if ox >= p.ow {
        return;
    }
    let npx = p.oh * p.ow;
    let ksz = p.kh * p.kw;
    let pix = oy * p.ow + ox;
    let g = gid.z / ksz;
    let k = gid.z - g * ksz;
    let ky = k / p.kw;
    let kx = k - ky * p.kw;
    let obase = (p.n * p.offset_groups * 2u * ksz + g * 2u * ksz + 2u * k) * npx + pix;
    let y = f32(oy * p.sh + ky * p.dh) - f32(p.ph) + offset[obase];
    let xx = f32(ox * p.sw + kx * p.dw) - f32(p.pw) + offset[obase + npx];
    // torchvision's rule: zero unless -1 < y < h and -1 < x < w, then each of
    // the four corners counts only where it lies inside the image.
    let valid = y > -1.0 && y < f32(p.h) && xx > -1.0 && xx < f32(p.w);
    let y0 = floor(y);
    let x0 = floor(xx);
    let ly = y - y0;
    let lx = xx - x0;
    let iy = i32(y0);
    let ix = i32(x0);
    let w00 = (1.0 - ly) * (1.0 - lx);
    let w01 = (1.0 - ly) * lx;
    let w10 = ly * (1.0 - lx);
    let w11 = ly * lx;
    let in_y0 = iy >= 0 && iy < i32(p.h);
    let in_y1 = iy + 1 >= 0 && iy + 1 < i32(p.h);
    let in_x0 = ix >= 0 && ix < i32(p.w);
    let in_x1 = ix + 1 >= 0 && ix + 1 < i32(p.w);
    // Corner offsets within a plane, clamped; the flags above drop those outside.
    let r0 = u32(clamp(iy, 0, i32(p.h) - 1)) * p.w;
    let r1 = u32(clamp(iy + 1, 0, i32(p.h) - 1)) * p.w;
    let c0 = u32(clamp(ix, 0, i32(p.w) - 1));
    let c1 = u32(clamp(ix + 1, 0, i32(p.w) - 1));
    var m = 1.0;
    if HAS_MASK {
        m = mask[(p.n * p.offset_groups * ksz + g * ksz + k) * npx + pix];
    }
    let cpg = p.cin / p.offset_groups;
    let plane = p.h * p.w;
    var xb = (p.n * p.cin + g * cpg) * plane;
    var ci = ((g * cpg) * ksz + k) * npx + pix;
    for (var c = 0u; c < cpg; c++) {
        let v00 = select(0.0, x[xb + r0 + c0], in_y0 && in_x0);
        let v01 = select(0.0, x[xb + r0 + c1], in_y0 && in_x1);
        let v10 = select(0.0, x[xb + r1 + c0], in_y1 && in_x0);
        let v11 = select(0.0, x[xb + r1 + c1], in_y1 && in_x1);
        var v = select(0.0, w00 * v00 + w01 * v01 + w10 * v10 + w11 * v11, valid);
        if HAS_MASK {
            v *= m;
        }
        cols[ci] = v;
        xb += plane;
        ci += ksz * npx;
    }
}
