//! The tubelet embedding: `y [rows, d] = patchify(x) · wᵀ + bias`, the
//! patches of [`super::patchify`] and `w [d, kt·kh·kw·3]` (the Conv3d
//! weight in pixel order, `ops::Patchify::pixel_order_weight`).

use super::linear::linear;
use super::patchify::patchify;
use super::{ReferenceOp, Values};
use crate::ops::{Activation, PatchEmbed};

/// All patches, then the reference linear layer.
pub fn patch_embed(op: &PatchEmbed, x: &[f32], w: &[f32], bias: Option<&[f32]>, y: &mut [f32]) {
    let mut patches = vec![0.0; op.rows() * op.cols()];
    let dims = [op.frames, op.height, op.width];
    patchify(x, &mut patches, op.batch, dims, op.tubelet);
    let y = &mut y[..op.rows() * op.d];
    linear(&patches, w, bias, y, op.cols(), op.d, Activation::None);
}

impl ReferenceOp for PatchEmbed {
    fn run_reference(&self, v: &Values, y: &mut [f32]) {
        let bias = self.bias.map(|b| v.get(b));
        patch_embed(self, v.get(self.x), v.get(self.w), bias, y);
    }
}
