//! The fused pre-norm encoder block (`ops::EncoderBlock`, made by
//! `passes::fuse_blocks` from seven ops): over `x [groups, tokens, d]`,
//! `x1 = x + proj(attention(qkv(LN1(x))))`,
//! `y = x1 + act2(fc2(act(fc1(LN2(x1)))))`, each step the reference op of
//! its own (LayerNorm, linear with bias, attention), the weights read
//! from the packed constant in `EncoderBlock::parts` order.

use super::attention::attention;
use super::layer_norm::layernorm;
use super::linear::linear;
use super::{ReferenceOp, Values};
use crate::ops::{Activation, EncoderBlock};

/// The block (see the module's doc): `x` and `y` `[groups·tokens, d]`,
/// `p` the packed weights.
pub fn encoder_block(op: &EncoderBlock, x: &[f32], p: &[f32], y: &mut [f32]) {
    let o = op.offsets();
    let lens = EncoderBlock::parts(op.d, op.mlp_dim);
    let part = |i: usize| &p[o[i]..o[i] + lens[i].1];
    let (d, m) = (op.d, op.mlp_dim);
    let rows = op.groups * op.tokens;
    let mut h = vec![0.0; rows * d];
    layernorm(x, part(0), part(1), &mut h, d, op.eps);
    let mut qkv = vec![0.0; rows * 3 * d];
    linear(
        &h,
        part(2),
        Some(part(3)),
        &mut qkv,
        d,
        3 * d,
        Activation::None,
    );
    let mut att = vec![0.0; rows * d];
    attention(&qkv, &mut att, op.tokens, op.heads, d / op.heads, op.causal);
    let mut x1 = vec![0.0; rows * d];
    linear(
        &att,
        part(4),
        Some(part(5)),
        &mut x1,
        d,
        d,
        Activation::None,
    );
    for i in 0..rows * d {
        x1[i] += x[i];
    }
    layernorm(&x1, part(6), part(7), &mut h, d, op.eps);
    let mut f = vec![0.0; rows * m];
    linear(&h, part(8), Some(part(9)), &mut f, d, m, op.act);
    let y = &mut y[..rows * d];
    linear(&f, part(10), Some(part(11)), y, m, d, op.act2);
    for i in 0..rows * d {
        y[i] += x1[i];
    }
}

impl ReferenceOp for EncoderBlock {
    fn run_reference(&self, v: &Values, y: &mut [f32]) {
        encoder_block(self, v.get(self.x), v.get(self.params), y);
    }
}
