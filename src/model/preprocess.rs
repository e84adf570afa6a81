//! Image preprocessing, exactly as the reference specifies it
//! (python/heightformer_ref/preprocess.py, rule "bilinear-half-pixel"):
//! BEVHeight's resize-and-crop geometry, half-pixel bilinear resampling
//! without antialiasing in f32, channel order, then (v − mean) / std.
//! One pass on the host, straight into the network's NCHW layout.

use super::camera::Resize;
use super::config::ModelConfig;

struct Axis {
    i: Vec<usize>,
    j: Vec<usize>,
    a: Vec<f32>,
}

fn axis(n_out: usize, offset: usize, n_src: usize, n_resized: usize) -> Axis {
    let mut ax = Axis { i: Vec::with_capacity(n_out), j: Vec::with_capacity(n_out), a: Vec::with_capacity(n_out) };
    let ratio = n_src as f64 / n_resized as f64;
    for x in 0..n_out {
        let s = (((x + offset) as f64 + 0.5) * ratio - 0.5).max(0.0);
        let i = (s.floor() as usize).min(n_src - 1);
        ax.i.push(i);
        ax.j.push((i + 1).min(n_src - 1));
        ax.a.push((s - i as f64) as f32);
    }
    ax
}

/// RGB8 pixels (row-major, `src_w × src_h`) → network input [3, H, W].
pub fn preprocess(rgb: &[u8], src_w: usize, src_h: usize, cfg: &ModelConfig) -> Vec<f32> {
    let (fh, fw) = (cfg.image.height, cfg.image.width);
    let mean = cfg.image.mean;
    let std = cfg.image.std;
    let bgr = cfg.image.channel_order == "bgr";
    let mut out = vec![0f32; 3 * fh * fw];
    let px = |y: usize, x: usize, c: usize| rgb[(y * src_w + x) * 3 + c] as f32;
    let write = |out: &mut [f32], y: usize, x: usize, rgbv: [f32; 3]| {
        for c in 0..3 {
            let v = if bgr { rgbv[2 - c] } else { rgbv[c] };
            out[(c * fh + y) * fw + x] = (v - mean[c]) / std[c];
        }
    };
    if (src_h, src_w) == (fh, fw) {
        for y in 0..fh {
            for x in 0..fw {
                write(&mut out, y, x, [px(y, x, 0), px(y, x, 1), px(y, x, 2)]);
            }
        }
        return out;
    }
    let r = Resize::new(src_h, src_w, fh, fw);
    let ax = axis(fw, r.crop_x, src_w, r.new_w);
    let ay = axis(fh, r.crop_y, src_h, r.new_h);
    for y in 0..fh {
        let (iy, jy, wy) = (ay.i[y], ay.j[y], ay.a[y]);
        for x in 0..fw {
            let (ix, jx, wx) = (ax.i[x], ax.j[x], ax.a[x]);
            let mut v = [0f32; 3];
            for (c, vc) in v.iter_mut().enumerate() {
                let top = (1.0 - wx) * px(iy, ix, c) + wx * px(iy, jx, c);
                let bot = (1.0 - wx) * px(jy, ix, c) + wx * px(jy, jx, c);
                *vc = (1.0 - wy) * top + wy * bot;
            }
            write(&mut out, y, x, v);
        }
    }
    out
}
