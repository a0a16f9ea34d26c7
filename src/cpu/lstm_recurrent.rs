//! Single-layer LSTM reference, PyTorch gate order i, f, g, o, zero initial state.

use super::unary::sigmoid;
use super::vector::dot;
use super::{CpuOp, Values};
use crate::ops::LstmRecurrent;

/// The recurrence over precomputed input projections `xproj [batch, steps, 4h]`
/// (`x·W_ihᵀ + bias`); returns the last hidden state in `y [batch, h]`.
pub fn lstm_recurrent(xproj: &[f32], w_hh: &[f32], y: &mut [f32], steps: usize, hidden: usize) {
    let h4 = 4 * hidden;
    for (b, out) in y.chunks_mut(hidden).enumerate() {
        let mut h = vec![0.0f32; hidden];
        let mut c = vec![0.0f32; hidden];
        for t in 0..steps {
            let xp = &xproj[(b * steps + t) * h4..][..h4];
            let gate =
                |row: usize, h: &[f32]| xp[row] + dot(&w_hh[row * hidden..(row + 1) * hidden], h);
            let mut h_new = vec![0.0f32; hidden];
            for j in 0..hidden {
                let i = sigmoid(gate(j, &h));
                let f = sigmoid(gate(hidden + j, &h));
                let g = gate(2 * hidden + j, &h).tanh();
                let o = sigmoid(gate(3 * hidden + j, &h));
                c[j] = f * c[j] + i * g;
                h_new[j] = o * c[j].tanh();
            }
            h = h_new;
        }
        out.copy_from_slice(&h);
    }
}

impl CpuOp for LstmRecurrent {
    fn run_cpu(&self, v: &Values, y: &mut [f32]) {
        let (xproj, w_hh) = (v.get(self.xproj), v.get(self.w_hh));
        lstm_recurrent(xproj, w_hh, y, self.steps, self.hidden);
    }
}
