//! A single-layer LSTM's recurrence over precomputed input projections
//! `xproj [batch, steps, 4h]` (`x · W_ihᵀ + bias`, PyTorch's gate order
//! i, f, g, o), zero initial state, `y [batch, h]` the last hidden state:
//! `z = xproj_t + W_hh · h`, `c = σ(z_f) ⊙ c + σ(z_i) ⊙ tanh(z_g)`,
//! `h = σ(z_o) ⊙ tanh(c)`.

use super::linear::dot;
use super::unary::sigmoid;
use super::{ReferenceOp, Values};
use crate::ops::LstmRecurrent;

/// The recurrence (see the module's doc); the batch is `y.len() / hidden`.
pub fn lstm_recurrent(xproj: &[f32], w_hh: &[f32], y: &mut [f32], steps: usize, hidden: usize) {
    let h4 = 4 * hidden;
    let batch = y.len() / hidden.max(1);
    for b in 0..batch {
        let mut h = vec![0.0f32; hidden];
        let mut c = vec![0.0f32; hidden];
        for t in 0..steps {
            let xp = &xproj[(b * steps + t) * h4..][..h4];
            let z: Vec<f32> = (0..h4)
                .map(|row| xp[row] + dot(&w_hh[row * hidden..(row + 1) * hidden], &h))
                .collect();
            for j in 0..hidden {
                let i = sigmoid(z[j]);
                let f = sigmoid(z[hidden + j]);
                let g = z[2 * hidden + j].tanh();
                let o = sigmoid(z[3 * hidden + j]);
                c[j] = f * c[j] + i * g;
                h[j] = o * c[j].tanh();
            }
        }
        y[b * hidden..(b + 1) * hidden].copy_from_slice(&h);
    }
}

impl ReferenceOp for LstmRecurrent {
    fn run_reference(&self, v: &Values, y: &mut [f32]) {
        let (xproj, w_hh) = (v.get(self.xproj), v.get(self.w_hh));
        let y = &mut y[..self.batch * self.hidden];
        lstm_recurrent(xproj, w_hh, y, self.steps, self.hidden);
    }
}
