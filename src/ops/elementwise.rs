//! Elementwise kernels: `shaders/elementwise.wgsl`. Unary activations and
//! exp; add and multiply with the broadcasts the network needs (same shape,
//! per-channel, per-sample-channel gates, scalars), with a fused activation.
//!
//! Tensors larger than one storage binding are processed in windows.

use crate::gpu::gpu_params;

use super::{grid_1d, shader, shape_err, window, Act};
use crate::gpu::{GpuError, KernelKey, Recorder, Result, ShaderSource, Tensor};

pub const SHADER: ShaderSource = shader!("elementwise", Params);

gpu_params! {
pub(crate) struct Params {
    n: u32,
    div: u32,
    modulo: u32,
    x_off: u32,
    y_off: u32,
    out_off: u32,
    /// Index of the window's first element in the whole tensor, so broadcasts
    /// stay aligned when a large tensor is processed in windows.
    base: u32,
    /// binary: 0 same shape (y[i]), 1 broadcast dividing in float arithmetic
    /// (every index up to 2^24), 2 broadcast dividing as integers.
    mode: u32,
    inv_div: f32,
    inv_modulo: f32,
    _p0: u32,
    _p1: u32,
}
}

#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Unary {
    Copy,
    Relu,
    Sigmoid,
    Gelu,
    Exp,
}

impl Unary {
    fn code(self) -> u32 {
        match self {
            Unary::Copy => 0,
            Unary::Relu => 1,
            Unary::Sigmoid => 2,
            Unary::Gelu => 3,
            Unary::Exp => 4,
        }
    }
    /// CPU reference.
    pub fn apply(self, x: f32) -> f32 {
        match self {
            Unary::Copy => x,
            Unary::Relu => Act::Relu.apply(x),
            Unary::Sigmoid => Act::Sigmoid.apply(x),
            Unary::Gelu => Act::Gelu.apply(x),
            Unary::Exp => x.exp(),
        }
    }
}

#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Binary {
    Add,
    Mul,
}

/// How `y` maps onto `x`: element `i` of `x` pairs with `y[(i / div) % modulo]`.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct Broadcast {
    pub div: usize,
    pub modulo: usize,
}

impl Broadcast {
    /// Right-aligned broadcasting in which the dimensions `y` shares with `x`
    /// are one contiguous run and all others are 1 (every broadcast in the
    /// network has this form).
    pub fn infer(x: &[usize], y: &[usize]) -> Option<Broadcast> {
        if y.len() > x.len() {
            return None;
        }
        let mut ya = vec![1; x.len() - y.len()];
        ya.extend_from_slice(y);
        let shared: Vec<usize> = (0..x.len()).filter(|&d| ya[d] != 1 || x[d] == 1).filter(|&d| ya[d] == x[d] && ya[d] != 1).collect();
        if (0..x.len()).any(|d| ya[d] != 1 && ya[d] != x[d]) {
            return None;
        }
        let (a, b) = match (shared.first(), shared.last()) {
            (Some(&a), Some(&b)) => (a, b + 1),
            _ => return Some(Broadcast { div: 1, modulo: 1 }),
        };
        if (a..b).any(|d| ya[d] != x[d]) {
            return None;
        }
        Some(Broadcast { div: x[b..].iter().product(), modulo: x[a..b].iter().product() })
    }
}

fn check_distinct(op: &'static str, a: &Tensor, out: &Tensor) -> Result<()> {
    if a.buffer_id() == out.buffer_id() {
        return Err(GpuError::Invalid { op, detail: "in-place operation: the output must be a different tensor from the inputs".into() });
    }
    Ok(())
}

/// Largest window (elements) that keeps a binding within the adapter's limit,
/// rounded down so window starts stay aligned.
fn window_len(rec: &Recorder<'_>) -> usize {
    let align = rec.gpu().limits().min_storage_buffer_offset_alignment as usize / 4;
    (rec.gpu().max_binding() as usize / 4 - align) / align * align
}

/// Records `out = f(x)`.
pub fn unary(rec: &mut Recorder<'_>, op: Unary, x: &Tensor, out: &Tensor) -> Result<()> {
    if x.numel() != out.numel() {
        return Err(shape_err("unary", format!("input {:?} and output {:?} differ in size", x.shape(), out.shape())));
    }
    check_distinct("unary", x, out)?;
    let key = KernelKey::new(&SHADER, "unary").with("OP", op.code());
    let n = x.numel();
    let step = window_len(rec);
    let mut s = 0;
    while s < n {
        let len = step.min(n - s);
        let (xb, x_off) = window(rec, x, s, len);
        let (ob, out_off) = window(rec, out, s, len);
        let p = Params { n: len as u32, div: 1, modulo: 1, x_off, y_off: 0, out_off, base: 0, ..bytemuck::Zeroable::zeroed() };
        let groups = grid_1d(rec, len)?;
        rec.dispatch(&SHADER, &key, &p, &[xb, ob], groups)?;
        s += len;
    }
    Ok(())
}

/// Broadcast indices up to this divide in float arithmetic (`div_small` in
/// common.wgsl).
const FLOAT_DIV_MAX: usize = 1 << 24;

/// Records `out = act(x ∘ y)` with `y` broadcast onto `x` (see [`Broadcast::infer`]).
pub fn binary(rec: &mut Recorder<'_>, op: Binary, x: &Tensor, y: &Tensor, out: &Tensor, act: Act) -> Result<()> {
    binary_with(rec, op, x, y, out, act, FLOAT_DIV_MAX)
}

/// `binary`, broadcasts dividing in float arithmetic up to `float_max`
/// (tests lower it to reach the integer division).
fn binary_with(rec: &mut Recorder<'_>, op: Binary, x: &Tensor, y: &Tensor, out: &Tensor, act: Act, float_max: usize) -> Result<()> {
    let name = "binary";
    if out.shape() != x.shape() {
        return Err(shape_err(name, format!("output {:?} must have the shape of the left operand {:?}", out.shape(), x.shape())));
    }
    check_distinct(name, x, out)?;
    check_distinct(name, y, out)?;
    let bc = Broadcast::infer(x.shape(), y.shape())
        .ok_or_else(|| shape_err(name, format!("cannot broadcast {:?} onto {:?}", y.shape(), x.shape())))?;
    let same = bc.div == 1 && bc.modulo == x.numel();
    let key = KernelKey::new(&SHADER, "binary").with("BOP", (op == Binary::Mul) as u32).with("ACT", act.code());
    let n = x.numel();
    let step = window_len(rec);
    let mut s = 0;
    while s < n {
        let len = step.min(n - s);
        let (xb, x_off) = window(rec, x, s, len);
        let (ob, out_off) = window(rec, out, s, len);
        let (yb, y_off, p_bc, base, mode) = if same {
            let (yb, y_off) = window(rec, y, s, len);
            (yb, y_off, Broadcast { div: 1, modulo: 1 }, 0, 0)
        } else {
            let (yb, y_off) = window(rec, y, 0, y.numel());
            (yb, y_off, bc, s, if s + len <= float_max { 1 } else { 2 })
        };
        let p = Params {
            n: len as u32,
            div: p_bc.div as u32,
            modulo: p_bc.modulo as u32,
            x_off,
            y_off,
            out_off,
            base: base as u32,
            mode,
            inv_div: 1.0 / p_bc.div as f32,
            inv_modulo: 1.0 / p_bc.modulo as f32,
            ..bytemuck::Zeroable::zeroed()
        };
        let groups = grid_1d(rec, len)?;
        rec.dispatch(&SHADER, &key, &p, &[xb, ob, yb], groups)?;
        s += len;
    }
    Ok(())
}

/// CPU reference for [`binary`].
pub fn binary_ref(op: Binary, x: &[f32], y: &[f32], bc: Broadcast, act: Act) -> Vec<f32> {
    x.iter()
        .enumerate()
        .map(|(i, &a)| {
            let b = y[(i / bc.div) % bc.modulo];
            act.apply(match op {
                Binary::Add => a + b,
                Binary::Mul => a * b,
            })
        })
        .collect()
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::gpu::DType;
    use crate::ops::testutil::{assert_close, gpu, rand_vec};

    #[test]
    fn broadcast_rules() {
        assert_eq!(Broadcast::infer(&[2, 3, 4, 5], &[2, 3, 1, 1]), Some(Broadcast { div: 20, modulo: 6 }));
        assert_eq!(Broadcast::infer(&[2, 3, 4, 5], &[3, 1, 1]), Some(Broadcast { div: 20, modulo: 3 }));
        assert_eq!(Broadcast::infer(&[2, 3, 4, 5], &[5]), Some(Broadcast { div: 1, modulo: 5 }));
        assert_eq!(Broadcast::infer(&[2, 3, 4, 5], &[1]), Some(Broadcast { div: 1, modulo: 1 }));
        assert_eq!(Broadcast::infer(&[2, 3, 4, 5], &[2, 3, 4, 5]), Some(Broadcast { div: 1, modulo: 120 }));
        assert_eq!(Broadcast::infer(&[2, 3, 4, 5], &[2, 1, 4, 1]), None);
        assert_eq!(Broadcast::infer(&[2, 3], &[4]), None);
    }

    #[test]
    fn unary_ops_match_reference() {
        let Some(g) = gpu() else { return };
        let n = 3 * 1007;
        let x: Vec<f32> = rand_vec(n, 1).iter().map(|v| v * 6.0).collect();
        let tx = g.upload(&[3, 1007], &x).unwrap();
        for op in [Unary::Copy, Unary::Relu, Unary::Sigmoid, Unary::Gelu, Unary::Exp] {
            let out = g.empty(&[3, 1007], DType::F32).unwrap();
            let mut rec = g.recorder();
            unary(&mut rec, op, &tx, &out).unwrap();
            rec.submit().unwrap();
            let want: Vec<f32> = x.iter().map(|&v| op.apply(v)).collect();
            // Transcendentals differ from libm by a few ulp: 1e-6.
            assert_close(&format!("{op:?}"), &g.read(&out).unwrap(), &want, 1e-6);
        }
    }

    #[test]
    fn binary_broadcasts_and_activation() {
        let Some(g) = gpu() else { return };
        let xs = [2usize, 5, 7, 9];
        let n: usize = xs.iter().product();
        let x = rand_vec(n, 3);
        for (ys, op, act) in [
            (vec![2usize, 5, 7, 9], Binary::Add, Act::Relu),
            (vec![2, 5, 1, 1], Binary::Mul, Act::None),
            (vec![5, 1, 1], Binary::Mul, Act::Sigmoid),
            (vec![1], Binary::Add, Act::None),
        ] {
            let y = rand_vec(ys.iter().product(), 4);
            let tx = g.upload(&xs, &x).unwrap();
            let ty = g.upload(&ys, &y).unwrap();
            let want = binary_ref(op, &x, &y, Broadcast::infer(&xs, &ys).unwrap(), act);
            // Broadcast indices divided in float arithmetic, then as integers.
            for float_max in [FLOAT_DIV_MAX, 0] {
                let out = g.empty(&xs, DType::F32).unwrap();
                let mut rec = g.recorder();
                binary_with(&mut rec, op, &tx, &ty, &out, act, float_max).unwrap();
                rec.submit().unwrap();
                assert_close(&format!("{op:?} {ys:?} float_max {float_max}"), &g.read(&out).unwrap(), &want, 1e-6);
            }
        }
    }

    /// 36 Mi floats (144 MiB) per tensor: more than one 128 MiB storage binding,
    /// so the add runs in windows at aligned offsets.
    #[test]
    fn tensor_larger_than_one_binding() {
        let Some(g) = gpu() else { return };
        let n = 36 * 1024 * 1024 + 13;
        assert!((n * 4) as u64 > g.max_binding(), "test must exceed the binding limit");
        let x: Vec<f32> = (0..n).map(|i| (i % 1009) as f32).collect();
        let y: Vec<f32> = (0..n).map(|i| (i % 31) as f32 * 0.5).collect();
        let tx = g.upload(&[n], &x).unwrap();
        let ty = g.upload(&[n], &y).unwrap();
        let out = g.empty(&[n], DType::F32).unwrap();
        let mut rec = g.recorder();
        binary(&mut rec, Binary::Add, &tx, &ty, &out, Act::None).unwrap();
        assert!(rec.dispatches() >= 2, "expected windowed dispatches");
        rec.submit().unwrap();
        let got = g.read(&out).unwrap();
        // Exact: small integers and halves add without rounding.
        for i in (0..n).step_by(4099).chain(n - 5..n) {
            assert_eq!(got[i], x[i] + y[i], "element {i}");
        }
        let bad = got.iter().zip(x.iter().zip(&y)).filter(|(g, (a, b))| **g != *a + *b).count();
        assert_eq!(bad, 0);
    }

    #[test]
    fn in_place_and_bad_broadcast_are_errors() {
        let Some(g) = gpu() else { return };
        let x = g.empty(&[4, 4], DType::F32).unwrap();
        let y = g.empty(&[3], DType::F32).unwrap();
        let mut rec = g.recorder();
        assert!(unary(&mut rec, Unary::Relu, &x, &x).unwrap_err().to_string().contains("in-place"));
        let out = g.empty(&[4, 4], DType::F32).unwrap();
        assert!(binary(&mut rec, Binary::Add, &x, &y, &out, Act::None).unwrap_err().to_string().contains("broadcast"));
    }
}
