//! The linear layer: `y[i, j] = act(Σ_k x'[i, k] · w[j, k] + bias[j]) + r[i, j]`,
//! `x [m, k]`, `w [n, k]` (PyTorch's layout), `y [m, n]`, the residual `r`
//! where the op has one, and `x' = x`, or with a folded LayerNorm
//! (`ops::RowNorm`) each row of x standardised: `(x − mean) / sqrt(var + eps)`.
//! One dot product per output, summed in k's order.

use super::layer_norm::standardise;
use super::unary::activate;
use super::{ReferenceOp, Values};
use crate::ops::{Activation, Linear};

/// `Σ_i a[i] · b[i]`, in i's order.
pub fn dot(a: &[f32], b: &[f32]) -> f32 {
    let mut s = 0.0f32;
    for i in 0..a.len() {
        s += a[i] * b[i];
    }
    s
}

/// `y[m, n] = act(Σ_k x[m, k] · w[n, k] + bias[n])`, m = `y.len() / n`.
pub fn linear(
    x: &[f32],
    w: &[f32],
    bias: Option<&[f32]>,
    y: &mut [f32],
    k: usize,
    n: usize,
    act: Activation,
) {
    let m = y.len().checked_div(n).unwrap_or(0);
    for i in 0..m {
        let row = &x[i * k..(i + 1) * k];
        for j in 0..n {
            let b = bias.map_or(0.0, |b| b[j]);
            y[i * n + j] = activate(act, dot(row, &w[j * k..(j + 1) * k]) + b);
        }
    }
}

impl ReferenceOp for Linear {
    fn run_reference(&self, v: &Values, y: &mut [f32]) {
        let (m, k, n) = (self.m, self.k, self.n);
        let x = &v.get(self.x)[..m * k];
        let standard;
        let x = match self.norm {
            Some(norm) => {
                let mut s = vec![0.0; m * k];
                standardise(x, &mut s, k, norm.eps);
                standard = s;
                &standard[..]
            }
            None => x,
        };
        let bias = self.bias.map(|b| v.get(b));
        let y = &mut y[..m * n];
        linear(x, v.get(self.w), bias, y, k, n, self.act);
        if let Some(r) = self.residual {
            let r = v.get(r);
            for i in 0..m * n {
                y[i] += r[i];
            }
        }
    }
}
