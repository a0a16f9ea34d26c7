//! Multi-head self-attention over packed projections:
//! `qkv [groups, tokens, 3d]` (each token's q, then k, then v, each `d =
//! heads · head_dim` wide, head h at columns `h·head_dim..`) →
//! `y [groups, tokens, d]`, for each group, head h and query i:
//! `s_j = q_i · k_j / sqrt(head_dim)`, `p = softmax(s)` over keys j (every
//! token, or j ≤ i where causal; the max subtracted first, as PyTorch),
//! `y_i = Σ_j p_j · v_j`.

use super::{ReferenceOp, Values};
use crate::ops::Attention;

/// One query row of one head: `out [head_dim] = Σ_j p_j · v_j` over the
/// group's `seq` (its `tokens · 3d` values); `keys` tokens are seen.
fn head_row(seq: &[f32], [i, h, keys]: [usize; 3], d: usize, out: &mut [f32]) {
    let dh = out.len();
    let scale = 1.0 / (dh as f32).sqrt();
    let q = &seq[i * 3 * d + h * dh..][..dh];
    let mut scores = vec![0.0f32; keys];
    for (j, s) in scores.iter_mut().enumerate() {
        let k = &seq[j * 3 * d + d + h * dh..][..dh];
        *s = super::linear::dot(q, k) * scale;
    }
    let mut max = f32::NEG_INFINITY;
    for &s in &scores {
        max = max.max(s);
    }
    let mut sum = 0.0f32;
    for s in scores.iter_mut() {
        *s = (*s - max).exp();
        sum += *s;
    }
    for (j, &s) in scores.iter().enumerate() {
        let v = &seq[j * 3 * d + 2 * d + h * dh..][..dh];
        let p = s / sum;
        for c in 0..dh {
            out[c] += p * v[c];
        }
    }
}

/// `qkv [groups, tokens, 3d]` → `y [groups, tokens, d]` (see the module's
/// doc); the group count is `y.len() / (tokens · d)`.
pub fn attention(
    qkv: &[f32],
    y: &mut [f32],
    tokens: usize,
    heads: usize,
    head_dim: usize,
    causal: bool,
) {
    let d = heads * head_dim;
    if tokens * d == 0 {
        return;
    }
    let groups = y.len() / (tokens * d);
    for g in 0..groups {
        let seq = &qkv[g * tokens * 3 * d..(g + 1) * tokens * 3 * d];
        for i in 0..tokens {
            let keys = if causal { i + 1 } else { tokens };
            for h in 0..heads {
                let out = &mut y[(g * tokens + i) * d + h * head_dim..][..head_dim];
                out.fill(0.0);
                head_row(seq, [i, h, keys], d, out);
            }
        }
    }
}

impl ReferenceOp for Attention {
    fn run_reference(&self, v: &Values, y: &mut [f32]) {
        let y = &mut y[..self.groups * self.tokens * self.heads * self.head_dim];
        let (t, h, dh) = (self.tokens, self.heads, self.head_dim);
        attention(v.get(self.qkv), y, t, h, dh, self.causal);
    }
}
