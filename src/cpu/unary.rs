//! Elementwise functions: GELU (both forms) and the sigmoid, also used by the
//! kernels that fuse them.

use super::{CpuOp, Values};
use crate::ops::{Activation, Unary, UnaryFn};

/// erf by Abramowitz & Stegun 7.1.26 (|error| ≤ 1.5e-7); the WGSL kernels use
/// the same formula, WGSL having no erf.
pub fn erf(x: f32) -> f32 {
    let s = x.signum();
    let a = x.abs();
    let t = 1.0 / (1.0 + 0.327_591_1 * a);
    let poly = t
        * (0.254_829_6
            + t * (-0.284_496_74 + t * (1.421_413_7 + t * (-1.453_152_1 + t * 1.061_405_4))));
    s * (1.0 - poly * (-a * a).exp())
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

/// The activation a linear layer fuses.
pub fn activate(act: Activation, x: f32) -> f32 {
    match act {
        Activation::None => x,
        Activation::GeluErf => gelu_erf(x),
        Activation::GeluTanh => gelu_tanh(x),
    }
}

impl CpuOp for Unary {
    fn run_cpu(&self, v: &Values, y: &mut [f32]) {
        let f = match self.f {
            UnaryFn::GeluErf => gelu_erf,
            UnaryFn::GeluTanh => gelu_tanh,
            UnaryFn::Sigmoid => sigmoid,
        };
        for (o, &x) in y.iter_mut().zip(v.get(self.x)) {
            *o = f(x);
        }
    }
}
