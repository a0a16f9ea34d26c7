//! Elementwise functions: GELU (both forms) and the sigmoid, also used by the
//! kernels that fuse them.

use super::{CpuOp, Values};
use crate::ops::{Activation, Unary, UnaryFn};

/// erf by Abramowitz & Stegun 7.1.26 (|error| ≤ 1.5e-7); the WGSL kernels use
/// the same formula, WGSL having no erf.
pub fn erf(x: f32) -> f32 {
    erf_with(x, f32::exp)
}

/// The formula of [`erf`] with the given `exp` (libm's for the reference,
/// [`exp_fast`] for the fast path).
#[inline(always)]
fn erf_with(x: f32, exp: impl Fn(f32) -> f32) -> f32 {
    let a = x.abs();
    let t = 1.0 / (1.0 + 0.327_591_1 * a);
    let poly = t
        * (0.254_829_6
            + t * (-0.284_496_74 + t * (1.421_413_7 + t * (-1.453_152_1 + t * 1.061_405_4))));
    (1.0 - poly * exp(-a * a)).copysign(x)
}

/// x·Φ(x).
pub fn gelu_erf(x: f32) -> f32 {
    0.5 * x * (1.0 + erf(x * std::f32::consts::FRAC_1_SQRT_2))
}

/// The tanh approximation of GELU.
pub fn gelu_tanh(x: f32) -> f32 {
    const C: f32 = 0.797_884_6; // sqrt(2/π)
    0.5 * x * (1.0 + (C * (x + 0.044_715 * x * x * x)).tanh())
}

/// 1 / (1 + e^−x).
pub fn sigmoid(x: f32) -> f32 {
    1.0 / (1.0 + (-x).exp())
}

/// e^x (saturating above x = 88) without a libm call, so that loops over it vectorise: x = n·ln2 + r,
/// |r| ≤ ln2/2, e^r by its degree-7 Taylor polynomial (relative error below
/// 2e-7 over the f32 range; tests/reference.rs holds it to `f32::exp`).
#[inline(always)]
pub fn exp_fast(x: f32) -> f32 {
    const LN2_HI: f32 = 0.693_145_75;
    const LN2_LO: f32 = 1.428_606_8e-6;
    let x = x.clamp(-87.3, 88.0);
    // Round to nearest by adding 1.5·2^23: the sum's low mantissa bits then
    // hold n itself (f32::round and `as i32` would stop the loop vectorising).
    const SHIFT: f32 = 12_582_912.0;
    let t = x * std::f32::consts::LOG2_E + SHIFT;
    let n = t - SHIFT;
    let r = x - n * LN2_HI - n * LN2_LO;
    let p = 1.0
        + r * (1.0
            + r * (0.5
                + r * (1.0 / 6.0
                    + r * (1.0 / 24.0 + r * (1.0 / 120.0 + r * (1.0 / 720.0 + r / 5040.0))))));
    // 2^n from the exponent bits: n + 127 is in [1, 254] after the clamp.
    let biased = t.to_bits().wrapping_sub(SHIFT.to_bits()).wrapping_add(127);
    p * f32::from_bits(biased << 23)
}

/// [`gelu_erf`] with [`exp_fast`]: the fast path's GELU.
#[inline(always)]
pub fn gelu_erf_fast(x: f32) -> f32 {
    0.5 * x * (1.0 + erf_with(x * std::f32::consts::FRAC_1_SQRT_2, exp_fast))
}

/// `row[j] = act(row[j] + bias[j])` in place, in loops the compiler
/// vectorises (one per activation, no call per element).
#[inline(always)]
pub fn bias_activate(row: &mut [f32], bias: Option<&[f32]>, act: Activation) {
    match (bias, act) {
        (None, Activation::None) => {}
        (Some(b), Activation::None) => row.iter_mut().zip(b).for_each(|(v, b)| *v += b),
        (Some(b), Activation::GeluErf) => row
            .iter_mut()
            .zip(b)
            .for_each(|(v, b)| *v = gelu_erf_fast(*v + b)),
        (None, Activation::GeluErf) => row.iter_mut().for_each(|v| *v = gelu_erf_fast(*v)),
        (b, Activation::GeluTanh) => {
            for (j, v) in row.iter_mut().enumerate() {
                *v = gelu_tanh(*v + b.map_or(0.0, |b| b[j]));
            }
        }
    }
}

super::wide_fn! {
    /// [`bias_activate`] on every row of `n` values of `y`.
    pub fn bias_activate_rows(y: &mut [f32], n: usize, bias: Option<&[f32]>, act: Activation) {
        for row in y.chunks_mut(n) {
            bias_activate(row, bias, act);
        }
    }
}

/// The activation a linear layer fuses.
pub fn activate(act: Activation, x: f32) -> f32 {
    match act {
        Activation::None => x,
        Activation::GeluErf => gelu_erf(x),
        Activation::GeluTanh => gelu_tanh(x),
    }
}

/// [`sigmoid`] with [`exp_fast`]: the fast path's sigmoid.
#[inline(always)]
pub fn sigmoid_fast(x: f32) -> f32 {
    1.0 / (1.0 + exp_fast(-x))
}

/// The reference: `y = f(x)` one value at a time through libm.
pub fn unary_reference(f: UnaryFn, x: &[f32], y: &mut [f32]) {
    let f = match f {
        UnaryFn::GeluErf => gelu_erf,
        UnaryFn::GeluTanh => gelu_tanh,
        UnaryFn::Sigmoid => sigmoid,
    };
    for (o, &x) in y.iter_mut().zip(x) {
        *o = f(x);
    }
}

super::wide_fn! {
    /// The fast path: `y = f(x)` in loops that vectorise (`exp_fast`); the
    /// tanh GELU stays on libm's tanh.
    pub fn unary_fast(f: UnaryFn, x: &[f32], y: &mut [f32]) {
        let pairs = y.iter_mut().zip(x);
        match f {
            UnaryFn::Sigmoid => pairs.for_each(|(o, &x)| *o = sigmoid_fast(x)),
            UnaryFn::GeluErf => pairs.for_each(|(o, &x)| *o = gelu_erf_fast(x)),
            UnaryFn::GeluTanh => pairs.for_each(|(o, &x)| *o = gelu_tanh(x)),
        }
    }
}

impl CpuOp for Unary {
    fn run_cpu(&self, v: &Values, y: &mut [f32]) {
        unary_fast(self.f, v.get(self.x), y);
    }
}
