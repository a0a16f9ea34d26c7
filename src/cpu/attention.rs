//! Multi-head attention on the fast CPU backend (the plain form is
//! `reference::attention`).

use rayon::prelude::*;

use super::gemm::{gemm_rows, pack_rows_into, pack_steps_into, Isa, BLOCK_ROWS};
use super::unary::exp_fast;
use super::{CpuOp, Values};
use crate::ops::Attention;

/// The fast path: per (group, head), K and V packed into panels, then for
/// each block of queries, head by head, S = Q·Kᵀ and O = softmax(S·scale)·V
/// on the micro-kernels of `cpu::gemm` (Q read in place at the 3d row
/// stride, O written in place at the d row stride), so only a block's
/// scores are ever in memory (they stay in the cache at every token
/// count). The packing and the query blocks run in parallel when the op is
/// big enough to pay for rayon's hand-off, one after the other below that.
///
/// # Panics
/// When `qkv` or `y` is shorter than the shape says.
#[allow(clippy::too_many_arguments)]
pub fn attention_gemm(
    qkv: &[f32],
    y: &mut [f32],
    groups: usize,
    tokens: usize,
    heads: usize,
    head_dim: usize,
    causal: bool,
) {
    let isa = [Isa::for_width(tokens), Isa::for_width(head_dim)];
    attention_on(isa, qkv, y, [groups, tokens, heads, head_dim], causal);
}

/// As [`attention_gemm`], with the micro-kernels `[for S, for O]` (which
/// this CPU must run).
///
/// # Panics
/// As [`attention_gemm`], or for an instruction set this CPU lacks.
pub fn attention_on(
    isa: [Isa; 2],
    qkv: &[f32],
    y: &mut [f32],
    [groups, n, heads, head_dim]: [usize; 4],
    causal: bool,
) {
    let d = heads * head_dim;
    assert!(qkv.len() >= groups * n * 3 * d && y.len() >= groups * n * d);
    assert!(isa.iter().all(|i| i.available()), "this CPU lacks {isa:?}");
    if groups * n * d == 0 {
        return;
    }
    let shape = Head {
        isa,
        n,
        heads,
        head_dim,
        causal,
    };
    let parallel = groups * heads * n * n * head_dim >= PARALLEL_WORK;
    let [keys_len, values_len] = shape.packed_lens();
    // Taken, not borrowed: a rayon worker waiting inside this op may run
    // another attention, which then packs into buffers of its own.
    let (mut keys, mut values) = PACKED.take();
    keys.resize(groups * heads * keys_len, 0.0);
    values.resize(groups * heads * values_len, 0.0);
    let pack = |(gh, (k, v)): (usize, (&mut [f32], &mut [f32]))| shape.pack(qkv, gh, k, v);
    if parallel {
        let per_head = keys
            .par_chunks_mut(keys_len)
            .zip(values.par_chunks_mut(values_len));
        per_head.enumerate().for_each(pack);
    } else {
        let per_head = keys.chunks_mut(keys_len).zip(values.chunks_mut(values_len));
        per_head.enumerate().for_each(pack);
    }
    let kv = Packed {
        keys: &keys,
        values: &values,
        lens: [keys_len, values_len],
    };
    // (group, first query, its block of y): whole rows, so blocks are apart.
    let blocks = y[..groups * n * d]
        .chunks_mut(n * d)
        .enumerate()
        .flat_map(|(g, yg)| {
            let rows = yg.chunks_mut(BLOCK_ROWS * d).enumerate();
            rows.map(move |(b, yb)| (g, b * BLOCK_ROWS, yb))
        });
    let run = |(g, q0, yb): (usize, usize, &mut [f32])| {
        let mut scores = SCORES.take();
        shape.block(qkv, &kv, [g, q0], &mut scores, yb);
        SCORES.set(scores);
    };
    if parallel {
        let blocks: Vec<_> = blocks.collect();
        blocks.into_par_iter().for_each(run);
    } else {
        blocks.for_each(run);
    }
    PACKED.set((keys, values));
}

thread_local! {
    /// The packed keys and values of the last attention this thread ran,
    /// kept for the next (every value is written before it is read): a
    /// fresh buffer past 128 KiB is new pages from the kernel, whose faults
    /// cost a small attention (16 tokens, batch 32) a third of its time.
    static PACKED: std::cell::Cell<(Vec<f32>, Vec<f32>)> = const { std::cell::Cell::new((Vec::new(), Vec::new())) };
}

thread_local! {
    /// A block's scores (`BLOCK_ROWS` · n values), kept for the thread's
    /// next block and next attention for the same reason as [`PACKED`]: a
    /// fresh buffer for each of rayon's jobs was zeroed new pages each time.
    static SCORES: std::cell::Cell<Vec<f32>> = const { std::cell::Cell::new(Vec::new()) };
}

/// Below this many score multiply-adds in all, attention runs on one thread.
const PARALLEL_WORK: usize = 1 << 17;

/// Every (group, head)'s K and V, packed as the micro-kernels read them,
/// head after head (`lens` values each).
struct Packed<'a> {
    keys: &'a [f32],
    values: &'a [f32],
    lens: [usize; 2],
}

impl Packed<'_> {
    /// (group, head) `gh`'s keys and values.
    fn head(&self, gh: usize) -> [&[f32]; 2] {
        let [k, v] = self.lens;
        [&self.keys[gh * k..][..k], &self.values[gh * v..][..v]]
    }
}

/// The shape every head shares.
struct Head {
    isa: [Isa; 2],
    n: usize,
    heads: usize,
    head_dim: usize,
    causal: bool,
}

impl Head {
    /// Where (group, head) `gh`'s Q starts in qkv; K is d later, V 2d.
    fn base(&self, gh: usize) -> usize {
        let (g, h) = (gh / self.heads, gh % self.heads);
        g * self.n * 3 * self.heads * self.head_dim + h * self.head_dim
    }

    /// Values per head of packed keys and of packed values.
    fn packed_lens(&self) -> [usize; 2] {
        let [nr_s, nr_o] = self.isa.map(|i| i.tile().1);
        let (n, dh) = (self.n, self.head_dim);
        [n.div_ceil(nr_s) * dh * nr_s, dh.div_ceil(nr_o) * n * nr_o]
    }

    /// K [n, dh] is S's weight (packed by key); V [n, dh] is O's, read step
    /// by step (packed by value column); into `keys` and `values`.
    fn pack(&self, qkv: &[f32], gh: usize, keys: &mut [f32], values: &mut [f32]) {
        let (n, dh, d) = (self.n, self.head_dim, self.heads * self.head_dim);
        let [nr_s, nr_o] = self.isa.map(|i| i.tile().1);
        let base = self.base(gh);
        pack_rows_into(&qkv[base + d..], [n, dh, 3 * d], nr_s, keys);
        pack_steps_into(&qkv[base + 2 * d..], [dh, n, 3 * d], nr_o, values);
    }

    /// Queries q0.. of group g, every head: `yb` is their rows of y.
    fn block(
        &self,
        qkv: &[f32],
        kv: &Packed,
        [g, q0]: [usize; 2],
        scores: &mut Vec<f32>,
        yb: &mut [f32],
    ) {
        let (n, dh) = (self.n, self.head_dim);
        let d = self.heads * dh;
        let rows = yb.len() / d;
        scores.resize(BLOCK_ROWS * n, 0.0);
        let scores = &mut scores[..rows * n];
        let scale = 1.0 / (dh as f32).sqrt();
        for h in 0..self.heads {
            let [keys, values] = kv.head(g * self.heads + h);
            let base = self.base(g * self.heads + h);
            let mut ptrs = [std::ptr::null::<f32>(); BLOCK_ROWS];
            for (r, p) in ptrs[..rows].iter_mut().enumerate() {
                *p = qkv[base + (q0 + r) * 3 * d..][..dh].as_ptr();
            }
            // SAFETY: each pointer starts a query row, `dh` values.
            unsafe { gemm_rows(self.isa[0], &ptrs[..rows], dh, keys, n, (scores, n), None) };
            let mut sums = [0f32; BLOCK_ROWS];
            let causal = self.causal.then_some(q0);
            softmax_block(self.isa[0], scores, n, scale, causal, &mut sums[..rows]);
            for (r, p) in ptrs[..rows].iter_mut().enumerate() {
                *p = scores[r * n..].as_ptr();
            }
            let o = &mut yb[h * dh..];
            // SAFETY: each pointer starts a row of scores, `n` values.
            unsafe { gemm_rows(self.isa[1], &ptrs[..rows], n, values, dh, (o, d), None) };
            // The softmax's division, done on the dh outputs, not the n weights.
            for (row, sum) in o.chunks_mut(d).zip(&sums[..rows]) {
                let inv = 1.0 / sum;
                row[..dh].iter_mut().for_each(|v| *v *= inv);
            }
        }
    }
}

super::wide_fn! {
    /// Each row of `n` scores → `exp(scale · (s − max))`, unnormalised, its
    /// sum in `sums` (the caller divides the outputs by it); with `causal:
    /// Some(q0)`, the rows are queries q0.. and query i keeps keys 0..=i
    /// (the others weigh 0). `scale` is positive, so the max of the scaled
    /// scores is the scaled max: one pass fewer, and no pass to normalise.
    fn softmax_rows(
        scores: &mut [f32],
        n: usize,
        scale: f32,
        causal: Option<usize>,
        sums: &mut [f32],
    ) {
        masked_rows(scores, n, causal, sums, |row, max| {
            // The exp loop vectorises only without the running sum.
            row.iter_mut().for_each(|s| *s = exp_fast((*s - max) * scale));
            super::vector::sum(row)
        });
    }
}

/// What both softmaxes do around their exps: each row of `n` scores with
/// the causal mask's zeros written (see [`softmax_rows`]), `exps(kept,
/// max)` on the scores it keeps, its result the row's sum in `sums`.
/// Inlined, so it runs with the caller's instruction set.
#[inline(always)]
fn masked_rows(
    scores: &mut [f32],
    n: usize,
    causal: Option<usize>,
    sums: &mut [f32],
    mut exps: impl FnMut(&mut [f32], f32) -> f32,
) {
    for (r, (row, sum)) in scores.chunks_mut(n).zip(sums).enumerate() {
        let kept = causal.map_or(n, |q0| (q0 + r + 1).min(n));
        let (row, masked) = row.split_at_mut(kept);
        masked.fill(0.0);
        let max = super::vector::max(row);
        *sum = exps(row, max);
    }
}

/// [`softmax_rows`] with explicit lanes on x86 tiles (the compiler fuses
/// no multiply into an add by itself, and the exp's polynomial is seven
/// of them): 16 wide on the AVX-512 tiles, 8 on the AVX2 one, the portable
/// loops on the portable tile, so that `attention_on` holds each of them to
/// the reference on any CPU that runs its tile (`tests/reference.rs`).
fn softmax_block(
    isa: Isa,
    scores: &mut [f32],
    n: usize,
    scale: f32,
    causal: Option<usize>,
    sums: &mut [f32],
) {
    #[cfg(target_arch = "x86_64")]
    {
        use super::lanes::{F32x16, F32x8, Lanes};
        let wide = matches!(isa, Isa::Avx512 | Isa::Avx512Half | Isa::Avx512Wide);
        if wide && F32x16::available() {
            // SAFETY: the CPU has AVX-512F, AVX2 and FMA (checked).
            return unsafe { fma::softmax_rows_avx512(scores, n, scale, causal, sums) };
        }
        if isa == Isa::Avx2 && F32x8::available() {
            // SAFETY: the CPU has AVX2 and FMA (checked).
            return unsafe { fma::softmax_rows_avx2(scores, n, scale, causal, sums) };
        }
    }
    softmax_rows(scores, n, scale, causal, sums);
}

#[cfg(target_arch = "x86_64")]
mod fma {
    use crate::cpu::lanes::{F32x16, F32x8, Lanes};
    use crate::cpu::unary::fma::exp2_nonpositive;

    /// `super::softmax_rows` on 16 lanes.
    ///
    /// # Safety
    /// The CPU has AVX-512F, AVX2 and FMA.
    #[target_feature(enable = "avx512f,avx2,fma")]
    pub unsafe fn softmax_rows_avx512(
        scores: &mut [f32],
        n: usize,
        scale: f32,
        causal: Option<usize>,
        sums: &mut [f32],
    ) {
        super::masked_rows(scores, n, causal, sums, |row, max| {
            // SAFETY: this function's promise.
            unsafe { row_exps::<F32x16>(row, max, scale) }
        });
    }

    /// `super::softmax_rows` on 8 lanes.
    ///
    /// # Safety
    /// The CPU has AVX2 and FMA.
    #[target_feature(enable = "avx2,fma")]
    pub unsafe fn softmax_rows_avx2(
        scores: &mut [f32],
        n: usize,
        scale: f32,
        causal: Option<usize>,
        sums: &mut [f32],
    ) {
        super::masked_rows(scores, n, causal, sums, |row, max| {
            // SAFETY: this function's promise.
            unsafe { row_exps::<F32x8>(row, max, scale) }
        });
    }

    /// `row → exp(scale · (row − max))`, returning its sum: two vectors a
    /// step, then one, then one value at a time, the sum kept beside the
    /// exps in the same pass. (Four vectors a step ran no faster: on 8
    /// lanes their constants no longer fit in the registers, and on 16
    /// spatiotemporal-224's attention took the same time.)
    ///
    /// # Safety
    /// The CPU has `L`'s instruction set.
    #[inline(always)]
    unsafe fn row_exps<L: Lanes>(row: &mut [f32], max: f32, scale: f32) -> f32 {
        // y = (x − max) · scale · log2 e = x · c − max · c, one FMA; y ≤ 0,
        // as x ≤ max.
        let c = scale * std::f32::consts::LOG2_E;
        // SAFETY (every block below): the caller's promise, and each
        // pointer starts N values of the row (its step's).
        let (c, b) = unsafe { (L::splat(c), L::splat(-max * c)) };
        let mut acc = unsafe { [L::splat(0.0); 2] };
        let mut steps = row.chunks_exact_mut(2 * L::N);
        for step in &mut steps {
            for (h, a) in acc.iter_mut().enumerate() {
                *a = unsafe { a.add(exp_in_place(step[L::N * h..].as_mut_ptr(), c, b)) };
            }
        }
        let mut ones = steps.into_remainder().chunks_exact_mut(L::N);
        for step in &mut ones {
            acc[0] = unsafe { acc[0].add(exp_in_place(step.as_mut_ptr(), c, b)) };
        }
        let sum = unsafe { acc[0].add(acc[1]).sum() };
        let tail = ones.into_remainder();
        tail.iter_mut()
            .for_each(|v| *v = super::exp_fast((*v - max) * scale));
        sum + tail.iter().sum::<f32>()
    }

    /// The N values at `at` → `2^(x · c + b)`, also returned.
    ///
    /// # Safety
    /// The CPU has `L`'s instruction set; `at` starts N writable values.
    #[inline(always)]
    unsafe fn exp_in_place<L: Lanes>(at: *mut f32, c: L, b: L) -> L {
        // SAFETY: the caller's promise.
        unsafe {
            let e = exp2_nonpositive(L::load(at).mul_add(c, b));
            e.store(at);
            e
        }
    }
}

impl CpuOp for Attention {
    fn run_cpu(&self, v: &Values, y: &mut [f32]) {
        attention_gemm(
            v.get(self.qkv),
            y,
            self.groups,
            self.tokens,
            self.heads,
            self.head_dim,
            self.causal,
        );
    }
}
