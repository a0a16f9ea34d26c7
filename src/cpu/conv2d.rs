//! 2-D convolution on the fast CPU backend: the im2col path: blocks of output pixels, each block one
//! GEMM against the `[cout, kh·kw·cin]` weight (already its layout), blocks
//! in parallel. The plans run 1×1 convolutions as one GEMM over pixels, the
//! other ungrouped ones as an indirect GEMM (`cpu::conv_indirect`: no
//! im2col copy, about twice as fast; im2col only for single-column kernels
//! under 16 channels), and depthwise ones on `cpu::depthwise`; grouped convolutions that are not depthwise
//! have no fast path and run `reference::conv2d`. `tests/reference.rs`
//! holds every fast path to the reference.

use std::cell::RefCell;

use rayon::prelude::*;

use super::conv_indirect::padded_bias;
use super::gemm::{gemm_packed_epilogue, Clamp, Epilogue};
use super::linear::{linear_gemm_on, Weight};
use super::unary::conv_activate;
use super::{CpuOp, PackedWeight, Values};
use crate::ops::{Activation, Conv2d, ConvActivation};

impl CpuOp for Conv2d {
    fn run_cpu(&self, v: &Values, y: &mut [f32]) {
        use super::conv_indirect::{conv2d_indirect, conv2d_indirect_packed, isa_for};
        let x = v.get(self.x);
        let bias = self.bias.map(|b| v.get(b));
        if self.groups != 1 {
            let w = v.get(self.w);
            if super::depthwise::is_depthwise(self) {
                super::depthwise::depthwise(self, x, w, bias, y);
            } else {
                // No fast path: the reference backend's convolution.
                crate::reference::conv2d::conv2d(self, x, w, bias, y);
            }
            return;
        }
        if let Some(u) = v.winograd(self.w) {
            super::winograd::conv2d_winograd_packed(self, x, u, bias, y);
            return;
        }
        if is_narrow_pointwise(self) {
            return narrow_pointwise(self, x, v.get(self.w), bias, y);
        }
        let w = v.weight(self.w);
        match (isa_for(self), is_pointwise(self), w) {
            (Some(_), false, Weight::Panels(isa, p)) => {
                conv2d_indirect_packed(self, x, (isa, p), bias, y)
            }
            (Some(isa), false, Weight::Rows(w)) => conv2d_indirect(self, x, w, bias, y, isa),
            _ => conv2d_gemm(self, x, w, bias, y),
        }
    }

    fn packed_weight(&self) -> Option<PackedWeight> {
        let k = self.kernel[0] * self.kernel[1] * self.cin;
        let packed = (self.groups == 1 && !is_narrow_pointwise(self))
            .then(|| PackedWeight::new(self.w, self.cout, k))
            .flatten();
        packed.map(|p| PackedWeight {
            winograd: super::winograd::choose(self),
            ..p
        })
    }
}

/// A 1×1 convolution without stride or padding: a linear layer over pixels.
fn is_pointwise(op: &Conv2d) -> bool {
    op.kernel == [1, 1] && op.stride == [1, 1] && op.pad == [0; 4]
}

/// A 1×1 convolution to fewer channels than [`NARROW`]: a tile's panel
/// would be mostly empty columns (MoveNet's centre head, 96 → 1, ran at
/// 2 GFLOP/s so).
fn is_narrow_pointwise(op: &Conv2d) -> bool {
    is_pointwise(op) && op.cout < NARROW
}

/// Output channels below which a 1×1 convolution is dot products.
const NARROW: usize = 4;

/// [`is_narrow_pointwise`] convolutions: each output a dot product of the
/// pixel's channels with the weight's row, then the bias and activation.
fn narrow_pointwise(op: &Conv2d, x: &[f32], w: &[f32], bias: Option<&[f32]>, y: &mut [f32]) {
    let (k, n) = (op.cin, op.cout);
    let m = op.batch * op.height * op.width;
    let pixels = 256;
    let work = m * k * n;
    super::for_rows(&mut y[..m * n], pixels * n, work, |b, yb| {
        let xs = &x[b * pixels * k..];
        for (p, yp) in yb.chunks_exact_mut(n).enumerate() {
            let xp = &xs[p * k..(p + 1) * k];
            for (j, o) in yp.iter_mut().enumerate() {
                let sum = super::vector::dot(xp, &w[j * k..(j + 1) * k]);
                *o = conv_activate(op.act, sum + bias.map_or(0.0, |b| b[j]));
            }
        }
    });
}

/// Output pixels per im2col block: about 256 KiB of patches, so a block
/// stays in the L2 cache while its GEMM reads it.
fn block_pixels(k: usize) -> usize {
    ((64 << 10) / k.max(1)).clamp(16, 4096)
}

thread_local! {
    static PATCHES: RefCell<Vec<f32>> = const { RefCell::new(Vec::new()) };
}

/// The fast path (groups = 1): `y = act(im2col(x) · wᵀ + bias)`.
///
/// # Panics
/// When a slice is shorter than the op's shapes say (the graph checks
/// every operand's length when the op is pushed), or for grouped convolutions.
pub fn conv2d_gemm(op: &Conv2d, x: &[f32], w: Weight, bias: Option<&[f32]>, y: &mut [f32]) {
    assert_eq!(op.groups, 1, "conv2d_gemm computes ungrouped convolutions");
    let [oh, ow] = op.out_size();
    let [kh, kw] = op.kernel;
    let (cin, cout) = (op.cin, op.cout);
    let k = kh * kw * cin;
    let m = op.batch * oh * ow;
    if is_pointwise(op) {
        let parallel = m * k * cout >= 1 << 18;
        if let (Weight::Panels(isa, p), Some(clamp)) = (w, Clamp::of(op.act)) {
            // The tiles add the bias and clamp as they store.
            let bias = padded_bias(bias, cout, isa.tile().1);
            let epilogue = Epilogue { bias: &bias, clamp };
            gemm_packed_epilogue(isa, x, p, y, [m, k, cout], parallel, epilogue);
            return;
        }
        // A 1×1 convolution is a linear layer over pixels.
        linear_gemm_on(x, w, bias, y, m, k, cout, Activation::None, parallel);
        activate_all(op.act, &mut y[..m * cout]);
        return;
    }
    let block = block_pixels(k);
    y[..m * cout]
        .par_chunks_mut(block * cout)
        .enumerate()
        .for_each(|(bi, yb)| {
            let first = bi * block;
            let rows = yb.len() / cout;
            PATCHES.with(|cell| {
                let mut patches = cell.borrow_mut();
                patches.resize(rows * k, 0.0);
                for r in 0..rows {
                    im2col_row(op, x, first + r, [oh, ow], &mut patches[r * k..(r + 1) * k]);
                }
                linear_gemm_on(
                    &patches,
                    w,
                    bias,
                    yb,
                    rows,
                    k,
                    cout,
                    Activation::None,
                    false,
                );
            });
            activate_all(op.act, yb);
        });
}

/// The patch of output pixel `p` (batch-major, then row, then column):
/// `[kh, kw, cin]`, zeros where the window leaves the image. Channels are
/// innermost, so a window row inside the image is `kw · cin` contiguous
/// values: one copy, not one per tap (with 3 channels, 12-byte copies
/// were most of the first layer's im2col).
fn im2col_row(op: &Conv2d, x: &[f32], p: usize, [oh, ow]: [usize; 2], out: &mut [f32]) {
    let (b, rest) = (p / (oh * ow), p % (oh * ow));
    let (oy, ox) = (rest / ow, rest % ow);
    let [kh, kw] = op.kernel;
    let (cin, width) = (op.cin, op.width);
    let span = kw * cin;
    let ix0 = (ox * op.stride[1]) as isize - op.pad[1] as isize;
    let inside = ix0 >= 0 && ix0 as usize + kw <= width;
    for ky in 0..kh {
        let dst = &mut out[ky * span..(ky + 1) * span];
        let iy = (oy * op.stride[0] + ky) as isize - op.pad[0] as isize;
        if iy < 0 || iy >= op.height as isize {
            dst.fill(0.0);
            continue;
        }
        let row = &x[(b * op.height + iy as usize) * width * cin..][..width * cin];
        if inside {
            dst.copy_from_slice(&row[ix0 as usize * cin..][..span]);
            continue;
        }
        for (kx, tap) in dst.chunks_exact_mut(cin).enumerate() {
            let ix = ix0 + kx as isize;
            if ix < 0 || ix >= width as isize {
                tap.fill(0.0);
            } else {
                tap.copy_from_slice(&row[ix as usize * cin..][..cin]);
            }
        }
    }
}

/// `act` over `y`, matched once so the common activations' loops vectorise.
fn activate_all(act: ConvActivation, y: &mut [f32]) {
    match act {
        ConvActivation::None => {}
        ConvActivation::Relu => y.iter_mut().for_each(|v| *v = v.max(0.0)),
        ConvActivation::LeakyRelu(slope) => y.iter_mut().for_each(|v| {
            *v = if *v >= 0.0 { *v } else { slope * *v };
        }),
        _ => y.iter_mut().for_each(|v| *v = conv_activate(act, *v)),
    }
}
