//! Single-layer LSTM reference, PyTorch gate order i, f, g, o, zero initial state.

use super::activation::sigmoid;
use super::linear::dot;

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

/// The whole LSTM: `x [batch, steps, in]`, `w_ih [4h, in]`, `w_hh [4h, h]`, `bias [4h]`.
pub fn lstm(
    x: &[f32],
    w_ih: &[f32],
    w_hh: &[f32],
    bias: &[f32],
    batch: usize,
    steps: usize,
    hidden: usize,
) -> Vec<f32> {
    let input = x.len() / (batch * steps);
    let mut xproj = vec![0.0; batch * steps * 4 * hidden];
    super::linear::linear(
        x,
        w_ih,
        Some(bias),
        &mut xproj,
        input,
        4 * hidden,
        crate::ops::Activation::None,
    );
    let mut y = vec![0.0; batch * hidden];
    lstm_recurrent(&xproj, w_hh, &mut y, steps, hidden);
    y
}
