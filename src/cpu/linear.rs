//! Linear layer reference: one dot product per output, rows in parallel.

use rayon::prelude::*;

use super::unary::activate;
use super::{CpuOp, Values};
use crate::ops::{Activation, Linear};

/// Dot product with eight partial sums, so the compiler can vectorise it.
pub fn dot(a: &[f32], b: &[f32]) -> f32 {
    let mut acc = [0.0f32; 8];
    let ca = a.chunks_exact(8);
    let cb = b.chunks_exact(8);
    let (ra, rb) = (ca.remainder(), cb.remainder());
    for (x, y) in ca.zip(cb) {
        for i in 0..8 {
            acc[i] += x[i] * y[i];
        }
    }
    let mut s: f32 = acc.iter().sum();
    for (x, y) in ra.iter().zip(rb) {
        s += x * y;
    }
    s
}

/// `y[m, n] = act(Σ_k x[m, k] · w[n, k] + bias[n])`.
pub fn linear(
    x: &[f32],
    w: &[f32],
    bias: Option<&[f32]>,
    y: &mut [f32],
    k: usize,
    n: usize,
    act: Activation,
) {
    y.par_chunks_mut(n)
        .zip(x.par_chunks(k))
        .for_each(|(yr, xr)| {
            for (j, out) in yr.iter_mut().enumerate() {
                let b = bias.map_or(0.0, |b| b[j]);
                *out = activate(act, dot(xr, &w[j * k..(j + 1) * k]) + b);
            }
        });
}

impl CpuOp for Linear {
    fn run_cpu(&self, v: &Values, y: &mut [f32]) {
        let bias = self.bias.map(|b| v.get(b));
        linear(
            v.get(self.x),
            v.get(self.w),
            bias,
            y,
            self.k,
            self.n,
            self.act,
        );
    }
}
