//! The tubelet embedding on the fast CPU backend (the reference is
//! `reference::patch_embed`). On a weight the
//! plan packed for a few outputs, an indirect GEMM (as
//! `cpu::conv_indirect`): a tubelet's row is kt · kh runs of 3 · kw
//! contiguous values of the clip, which the micro-kernels read where they
//! lie, one run per tap, so no patch is copied. Otherwise one slab of
//! tokens (one clip's tubelet frame) at a time is patched into a buffer of
//! its own and multiplied (`linear_gemm_on`), so the patches of the whole
//! batch are never in memory.

use rayon::prelude::*;

use super::conv_indirect::{padded_bias, panel_groups, store, Output};
use super::gemm::{block_rows, tile, Isa};
use super::linear::{linear_gemm_on, Weight};
use super::patchify::slab_rows;
use super::{CpuOp, PackedWeight, Values};
use crate::ops::{Activation, ConvActivation, PatchEmbed};

/// The fast paths (see the module's doc): on a packed weight of at most
/// `INDIRECT_PANELS` panels the indirect GEMM, else slabs in parallel,
/// each patched and multiplied on its thread.
pub fn patch_embed(op: &PatchEmbed, x: &[f32], w: Weight, bias: Option<&[f32]>, y: &mut [f32]) {
    if let Weight::Panels(isa, w) = w {
        if op.d.div_ceil(isa.tile().1) <= INDIRECT_PANELS {
            return patch_embed_indirect(op, x, (isa, w), bias, y);
        }
    }
    let [kt, kh, kw] = op.tubelet;
    let nt = op.frames / kt;
    let tokens = (op.height / kh) * (op.width / kw);
    let (cols, d) = (op.cols(), op.d);
    let dims = [op.frames, op.height, op.width];
    let slabs = op.batch * nt;
    // One slab: its GEMM may use every thread; more: one slab per thread.
    let slab = |(i, ys): (usize, &mut [f32])| {
        let (b, tp) = (i / nt, i % nt);
        let mut buf = SLAB.take();
        buf.resize(tokens * cols, 0.0);
        slab_rows(x, &mut buf, b * op.frames + tp * kt, dims, op.tubelet);
        let par = slabs == 1 && tokens * cols * d >= super::linear::PARALLEL_WORK;
        linear_gemm_on(&buf, w, bias, ys, tokens, cols, d, Activation::None, par);
        SLAB.set(buf);
    };
    y.par_chunks_mut(tokens * d).enumerate().for_each(slab);
}

thread_local! {
    /// A slab's patches (tokens · cols values, every one written before it
    /// is read), kept for the thread's next slab and next call, as
    /// attention keeps its buffers: a fresh one for each of rayon's jobs
    /// was zeroed new pages each time (1.2 MB on spatiotemporal-224).
    static SLAB: std::cell::Cell<Vec<f32>> = const { std::cell::Cell::new(Vec::new()) };
}

/// Weight panels (`NR` outputs each) up to which the indirect GEMM runs.
/// Each panel reads the block's runs again, scattered over the clip where
/// no prefetcher follows them; past this, copying them into rows once is
/// faster (measured on 2-frame 16 × 16 tubelets: the indirect GEMM 22 %
/// faster at 4 panels, 13 % slower at 12).
const INDIRECT_PANELS: usize = 4;

/// The fast path on a weight packed for `isa` (see the module's doc): jobs
/// of (panel group, block of tokens) over every slab of the batch at once.
///
/// # Panics
/// When `w` is not packed for `isa`, this CPU lacks `isa`, or a slice is
/// shorter than the op's shapes say.
fn patch_embed_indirect(
    op: &PatchEmbed,
    x: &[f32],
    (isa, w): (Isa, &[f32]),
    bias: Option<&[f32]>,
    y: &mut [f32],
) {
    let (mr, nr) = isa.tile();
    let (m, d, cols) = (op.rows(), op.d, op.cols());
    assert!(isa.available(), "this CPU lacks {isa:?}");
    assert_eq!(
        w.len(),
        d.div_ceil(nr) * cols * nr,
        "w is not packed for {isa:?}"
    );
    assert!(x.len() >= op.batch * op.frames * op.height * op.width * 3);
    if m == 0 || d == 0 {
        return;
    }
    let padded_bias = padded_bias(bias, d, nr);
    let out = Output::new(&mut y[..m * d]);
    let rows = block_rows(m, mr);
    let blocks = m.div_ceil(rows);
    let panels = d.div_ceil(nr);
    let [groups, per_group] = panel_groups(blocks, panels);
    let job = |j: usize| {
        let (g, b) = (j / blocks, j % blocks);
        let span = [b * rows, rows.min(m - b * rows)];
        let panels = g * per_group..((g + 1) * per_group).min(panels);
        // SAFETY: job j writes only its block's rows in its group's
        // panels, which no other job writes (`Output`).
        unsafe { tubelet_block(op, x, (isa, w), &padded_bias, span, panels, out) };
    };
    if m * cols * d >= super::linear::PARALLEL_WORK {
        (0..groups * blocks).into_par_iter().for_each(job);
    } else {
        (0..groups * blocks).for_each(job);
    }
}

/// Tokens `first..first + count` (over all slabs) in the weight's
/// `panels`: every `MR × NR` tile, rows past the block's end repeating its
/// last token (and not stored).
///
/// # Safety
/// No other live slice covers those rows' channels in those panels of `out`.
unsafe fn tubelet_block(
    op: &PatchEmbed,
    x: &[f32],
    (isa, w): (Isa, &[f32]),
    bias: &[f32],
    [first, count]: [usize; 2],
    panels: std::ops::Range<usize>,
    out: Output,
) {
    let (mr, nr) = isa.tile();
    let [kt, kh, kw] = op.tubelet;
    let (taps, run, d) = (kt * kh, 3 * kw, op.d);
    let tiles = count.div_ceil(mr);
    let mut ptrs = vec![std::ptr::null::<f32>(); tiles * taps * mr];
    for (slot, row) in (0..tiles * mr).map(|s| (s, first + s.min(count - 1))) {
        let start = tubelet_start(op, row);
        for t in 0..taps {
            let at = start + ((t / kh) * op.height * op.width + (t % kh) * op.width) * 3;
            ptrs[(slot / mr) * taps * mr + t * mr + slot % mr] = x[at..at + run].as_ptr();
        }
    }
    let mut acc = [0f32; super::gemm::ACC];
    for panel in panels {
        let wp = &w[panel * taps * run * nr..(panel + 1) * taps * run * nr];
        let (c0, width) = (panel * nr, nr.min(d - panel * nr));
        for (t, rows) in ptrs.chunks_exact(taps * mr).enumerate() {
            // SAFETY: every pointer starts a run of `run` values of x.
            unsafe { tile(isa, rows, wp, run, &mut acc) };
            for r in 0..mr.min(count - t * mr) {
                // SAFETY: this job's row and panel (the caller's promise).
                let cells = unsafe { out.cells(first + t * mr + r, d, c0, width) };
                let sums = &acc[r * nr..r * nr + width];
                store(ConvActivation::None, sums, &bias[c0..c0 + width], cells);
            }
        }
    }
}

/// Where token `row`'s tubelet starts in x (its first frame's top-left
/// pixel); its runs are rows and frames apart from there.
fn tubelet_start(op: &PatchEmbed, row: usize) -> usize {
    let [kt, kh, kw] = op.tubelet;
    let (gh, gw) = (op.height / kh, op.width / kw);
    let per_clip = (op.frames / kt) * gh * gw;
    let (b, rest) = (row / per_clip, row % per_clip);
    let (tp, cell) = (rest / (gh * gw), rest % (gh * gw));
    let frame = b * op.frames + tp * kt;
    ((frame * op.height + (cell / gw) * kh) * op.width + (cell % gw) * kw) * 3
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
