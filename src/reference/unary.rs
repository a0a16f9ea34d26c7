//! `y[i] = f(x[i])` for each [`UnaryFn`], and the scalar activations the
//! other reference ops fuse (a linear layer's GELU, the LSTM's gates).
//!
//! erf is Abramowitz & Stegun 7.1.26: |erf(x) − formula| ≤ 1.5e-7 for every
//! x in exact arithmetic; evaluated in f32 with libm's `exp`, the result is
//! within about 2.5e-7 of erf (the GPU kernels use the same formula, WGSL
//! having no erf). GELU(x) = x·Φ(x) then errs by at most |x|/2 times that.

use super::{ReferenceOp, Values};
use crate::ops::{Activation, Unary, UnaryFn};

/// erf(x), Abramowitz & Stegun 7.1.26 (see the module's doc for its accuracy).
pub fn erf(x: f32) -> f32 {
    let a = x.abs();
    let t = 1.0 / (1.0 + 0.327_591_1 * a);
    let poly = t
        * (0.254_829_6
            + t * (-0.284_496_74 + t * (1.421_413_7 + t * (-1.453_152_1 + t * 1.061_405_4))));
    (1.0 - poly * (-a * a).exp()).copysign(x)
}

/// x·Φ(x) = x/2 · (1 + erf(x/√2)), PyTorch's `nn.GELU()`.
pub fn gelu_erf(x: f32) -> f32 {
    0.5 * x * (1.0 + erf(x * std::f32::consts::FRAC_1_SQRT_2))
}

/// x/2 · (1 + tanh(√(2/π) · (x + 0.044715 x³))), PyTorch's `nn.GELU("tanh")`.
pub fn gelu_tanh(x: f32) -> f32 {
    const C: f32 = 0.797_884_6; // sqrt(2/π)
    0.5 * x * (1.0 + (C * (x + 0.044_715 * x * x * x)).tanh())
}

/// 1 / (1 + e^−x).
pub fn sigmoid(x: f32) -> f32 {
    1.0 / (1.0 + (-x).exp())
}

/// The activation a linear layer fuses, on one value.
pub fn activate(act: Activation, x: f32) -> f32 {
    match act {
        Activation::None => x,
        Activation::GeluErf => gelu_erf(x),
        Activation::GeluTanh => gelu_tanh(x),
    }
}

/// `f` on one value.
pub fn apply(f: UnaryFn, x: f32) -> f32 {
    match f {
        UnaryFn::GeluErf => gelu_erf(x),
        UnaryFn::GeluTanh => gelu_tanh(x),
        UnaryFn::Sigmoid => sigmoid(x),
    }
}

/// `y[i] = f(x[i])`.
pub fn unary(f: UnaryFn, x: &[f32], y: &mut [f32]) {
    for i in 0..y.len() {
        y[i] = apply(f, x[i]);
    }
}

impl ReferenceOp for Unary {
    fn run_reference(&self, v: &Values, y: &mut [f32]) {
        unary(self.f, &v.get(self.x)[..self.len], &mut y[..self.len]);
    }
}
