//! The linear layer on the fast CPU backend (`reference::linear` is the
//! plain one): the packed micro-kernels of `cpu::gemm` on a weight
//! the plan packed, else `matrixmultiply`; row blocks on every thread for
//! large layers, each block's fused layer norm, bias, activation and
//! residual done while it is cached). `tests/reference.rs` holds it to the
//! reference.

use rayon::prelude::*;

use super::gemm::{gemm_packed_around, Isa};
use super::unary::bias_activate_rows;
use super::{CpuOp, PackedWeight, Values};
use crate::ops::{Activation, Linear};

/// Below this many multiply-adds one thread is faster than a parallel GEMM
/// (rayon's start-up costs tens of microseconds).
pub(crate) const PARALLEL_WORK: usize = 1 << 18;

/// Rows per block when a GEMM is split across threads.
const ROW_BLOCK: usize = 16;

/// `y [m, n] = x [m, k] · w [n, k]ᵀ` on this thread, through
/// `matrixmultiply` (the fastest of three on the models' shapes,
/// benches/gemm.rs).
pub fn sgemm_nt(x: &[f32], w: &[f32], y: &mut [f32], m: usize, k: usize, n: usize) {
    assert!(x.len() >= m * k && w.len() >= n * k && y.len() >= m * n);
    if m == 0 || n == 0 {
        return;
    }
    // SAFETY: the assert keeps every index the strides reach in bounds: x is
    // m×k row-major (strides k, 1), wᵀ is read as k×n through w's rows
    // (strides 1, k), y is m×n row-major (strides n, 1); y aliases neither.
    unsafe {
        matrixmultiply::sgemm(
            m,
            k,
            n,
            1.0,
            x.as_ptr(),
            k as isize,
            1,
            w.as_ptr(),
            1,
            k as isize,
            0.0,
            y.as_mut_ptr(),
            n as isize,
            1,
        );
    }
}

/// The fast path: `y[m, n] = act(x[m, k] · w[n, k]ᵀ + bias)` through a
/// blocked GEMM, then the bias and activation per row.
///
/// # Panics
/// When a slice is shorter than its shape says (the graph checks every
/// operand's length when the op is pushed).
#[allow(clippy::too_many_arguments)]
pub fn linear_gemm(
    x: &[f32],
    w: &[f32],
    bias: Option<&[f32]>,
    y: &mut [f32],
    m: usize,
    k: usize,
    n: usize,
    act: Activation,
) {
    let parallel = m * n * k >= PARALLEL_WORK;
    linear_gemm_on(x, Weight::Rows(w), bias, y, m, k, n, act, parallel);
}

/// A weight `[n, k]` as the GEMM reads it.
#[derive(Clone, Copy)]
pub enum Weight<'a> {
    /// PyTorch's layout, row by row (through `matrixmultiply`).
    Rows(&'a [f32]),
    /// Packed into panels for the micro-kernels of `isa` (`cpu::gemm::pack`,
    /// done once when the plan is made).
    Panels(Isa, &'a [f32]),
}

impl std::fmt::Debug for Weight<'_> {
    /// The form, not the values.
    fn fmt(&self, f: &mut std::fmt::Formatter) -> std::fmt::Result {
        match self {
            Weight::Rows(w) => write!(f, "Rows({} values)", w.len()),
            Weight::Panels(isa, w) => write!(f, "Panels({isa:?}, {} values)", w.len()),
        }
    }
}

/// As [`linear_gemm`], on all threads or on the calling one (for callers
/// that already run blocks in parallel).
///
/// # Panics
/// As [`linear_gemm`].
#[allow(clippy::too_many_arguments)]
pub fn linear_gemm_on(
    x: &[f32],
    w: Weight,
    bias: Option<&[f32]>,
    y: &mut [f32],
    m: usize,
    k: usize,
    n: usize,
    act: Activation,
    parallel: bool,
) {
    let shape = [m, k, n];
    linear_gemm_around(x, w, bias, y, shape, act, parallel, Around::default());
}

/// What a linear layer does besides its GEMM, its bias and its activation
/// (`Linear`'s fused layer norm and residual).
#[derive(Clone, Copy, Debug, Default)]
pub struct Around<'a> {
    /// Each row of x standardised first (a layer norm whose affine is
    /// folded into the weight), with this epsilon.
    pub standardise: Option<f32>,
    /// `[m, n]`, added to y after the activation.
    pub residual: Option<&'a [f32]>,
}

/// `y = act(x' · wᵀ + bias) + residual`, x' = x or x standardised (see
/// [`Around`]). On packed weights each block of rows is standardised,
/// multiplied and finished while it is in the cache; on `Weight::Rows`
/// each step is a pass over the whole.
///
/// # Panics
/// As [`linear_gemm`].
#[allow(clippy::too_many_arguments)]
pub fn linear_gemm_around(
    x: &[f32],
    w: Weight,
    bias: Option<&[f32]>,
    y: &mut [f32],
    [m, k, n]: [usize; 3],
    act: Activation,
    parallel: bool,
    around: Around,
) {
    assert!(bias.is_none_or(|b| b.len() >= n));
    assert!(around.residual.is_none_or(|r| r.len() >= m * n));
    let bias = bias.map(|b| &b[..n]);
    let plain = bias.is_none() && act == Activation::None;
    let finish = |row: usize, yb: &mut [f32]| {
        if !plain {
            bias_activate_rows(yb, n, bias, act);
        }
        if let Some(r) = around.residual {
            add_in_place(yb, &r[row * n..][..yb.len()]);
        }
    };
    let x = &x[..m * k];
    match w {
        Weight::Rows(w) => {
            let standard = around.standardise.map(|eps| {
                let mut s = vec![0.0; m * k];
                super::layer_norm::standardise(x, &mut s, k, eps);
                s
            });
            rows_gemm(standard.as_deref().unwrap_or(x), w, y, [m, k, n], parallel);
            finish(0, &mut y[..m * n]);
        }
        Weight::Panels(isa, w) => {
            let standardise = around.standardise.map(|eps| {
                move |xb: &[f32], out: &mut [f32]| {
                    super::layer_norm::standardise_rows(xb, out, k, eps)
                }
            });
            let prep = standardise.as_ref().map(|f| f as super::gemm::Prep);
            gemm_packed_around(isa, x, w, y, [m, k, n], parallel, prep, finish);
        }
    }
}

/// `y = x · wᵀ` through `matrixmultiply`, row blocks on every thread when
/// `parallel`.
fn rows_gemm(x: &[f32], w: &[f32], y: &mut [f32], [m, k, n]: [usize; 3], parallel: bool) {
    assert!(x.len() >= m * k && w.len() >= n * k && y.len() >= m * n);
    let threads = rayon::current_num_threads();
    if parallel && threads > 1 && m >= 2 * ROW_BLOCK {
        // Row blocks on every thread, each its own single-threaded GEMM
        // (matrixmultiply has no thread pool of its own here).
        let rows = m.div_ceil(threads).div_ceil(ROW_BLOCK) * ROW_BLOCK;
        y[..m * n]
            .par_chunks_mut(rows * n)
            .zip(x[..m * k].par_chunks(rows * k))
            .for_each(|(yb, xb)| sgemm_nt(xb, w, yb, xb.len() / k, k, n));
    } else {
        sgemm_nt(x, w, y, m, k, n);
    }
}

super::wide_fn! {
    /// `y += r`.
    fn add_in_place(y: &mut [f32], r: &[f32]) {
        y.iter_mut().zip(r).for_each(|(a, b)| *a += b);
    }
}

impl CpuOp for Linear {
    fn packed_weight(&self) -> Option<PackedWeight> {
        PackedWeight::new(self.w, self.n, self.k)
    }

    fn run_cpu(&self, v: &Values, y: &mut [f32]) {
        let bias = self.bias.map(|b| v.get(b));
        let around = Around {
            standardise: self.norm.map(|norm| norm.eps),
            residual: self.residual.map(|r| v.get(r)),
        };
        let w = v.weight(self.w);
        let parallel = self.m * self.n * self.k >= PARALLEL_WORK;
        let shape = [self.m, self.k, self.n];
        let x = v.get(self.x);
        linear_gemm_around(x, w, bias, y, shape, self.act, parallel, around);
    }
}
