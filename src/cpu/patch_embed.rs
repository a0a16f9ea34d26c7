//! The tubelet embedding on the CPU, twice: the reference (all patches,
//! then the reference linear layer) and the fast path the plans run, which
//! patches one slab of tokens (one clip's tubelet frame) at a time into a
//! buffer of its own and multiplies it (`linear_gemm_on`), so the patches of the
//! whole batch are never in memory.

use rayon::prelude::*;

use super::linear::{linear, linear_gemm_on, Weight};
use super::patchify::{patchify, slab_rows};
use super::{CpuOp, PackedWeight, Values};
use crate::ops::{Activation, PatchEmbed};

/// Patchify, then `y = patches · wᵀ + bias` with the reference linear layer.
pub fn patch_embed_reference(
    op: &PatchEmbed,
    x: &[f32],
    w: &[f32],
    bias: Option<&[f32]>,
    y: &mut [f32],
) {
    let mut patches = vec![0.0; op.rows() * op.cols()];
    let dims = [op.frames, op.height, op.width];
    patchify(x, &mut patches, op.batch, dims, op.tubelet);
    linear(&patches, w, bias, y, op.cols(), op.d, Activation::None);
}

/// The fast path: slabs in parallel, each patched and multiplied on its thread.
pub fn patch_embed(op: &PatchEmbed, x: &[f32], w: Weight, bias: Option<&[f32]>, y: &mut [f32]) {
    let [kt, kh, kw] = op.tubelet;
    let nt = op.frames / kt;
    let tokens = (op.height / kh) * (op.width / kw);
    let (cols, d) = (op.cols(), op.d);
    let dims = [op.frames, op.height, op.width];
    let slabs = op.batch * nt;
    // One slab: its GEMM may use every thread; more: one slab per thread.
    let slab = |buf: &mut Vec<f32>, (i, ys): (usize, &mut [f32])| {
        let (b, tp) = (i / nt, i % nt);
        slab_rows(x, buf, b * op.frames + tp * kt, dims, op.tubelet);
        let par = slabs == 1 && tokens * cols * d >= super::linear::PARALLEL_WORK;
        linear_gemm_on(buf, w, bias, ys, tokens, cols, d, Activation::None, par);
    };
    let new_buf = || vec![0.0; tokens * cols];
    y.par_chunks_mut(tokens * d)
        .enumerate()
        .for_each_init(new_buf, slab);
}

impl CpuOp for PatchEmbed {
    fn run_cpu(&self, v: &Values, y: &mut [f32]) {
        let bias = self.bias.map(|b| v.get(b));
        patch_embed(self, v.get(self.x), v.weight(self.w), bias, y);
    }

    fn packed_weight(&self) -> Option<PackedWeight> {
        PackedWeight::new(self.w, self.d, self.cols())
    }
}
