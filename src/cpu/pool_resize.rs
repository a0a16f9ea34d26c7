//! Max-pooling and resizing of channels-last images, the references: one
//! output at a time from the formulas of `ops::MaxPool2d` and `ops::Resize2d`.
//! The ops run the row-wise fast paths of `cpu::pool_fast`, which
//! `tests/reference.rs` holds to these.

use super::{CpuOp, Values};
use crate::ops::{MaxPool2d, Resize2d, ResizeMode};

impl CpuOp for MaxPool2d {
    fn run_cpu(&self, v: &Values, y: &mut [f32]) {
        super::pool_fast::max_pool(self, v.get(self.x), y);
    }
}

impl CpuOp for Resize2d {
    fn run_cpu(&self, v: &Values, y: &mut [f32]) {
        super::pool_fast::resize(self, v.get(self.x), y);
    }
}

/// The reference max-pool: each output from its window, padding ignored.
pub fn max_pool_reference(op: &MaxPool2d, x: &[f32], y: &mut [f32]) {
    let [oh, ow] = op.out_size();
    let c = op.channels;
    let mut out = y.iter_mut();
    for b in 0..op.batch {
        for oy in 0..oh {
            for ox in 0..ow {
                for ch in 0..c {
                    let mut m = f32::NEG_INFINITY;
                    for ky in 0..op.kernel[0] {
                        let iy = (oy * op.stride[0] + ky) as isize - op.pad[0] as isize;
                        for kx in 0..op.kernel[1] {
                            let ix = (ox * op.stride[1] + kx) as isize - op.pad[1] as isize;
                            if iy >= 0
                                && ix >= 0
                                && (iy as usize) < op.height
                                && (ix as usize) < op.width
                            {
                                m = m.max(
                                    x[((b * op.height + iy as usize) * op.width + ix as usize) * c
                                        + ch],
                                );
                            }
                        }
                    }
                    if let Some(o) = out.next() {
                        *o = m;
                    }
                }
            }
        }
    }
}

/// The two source indices and the weight of the second, for output `o` of
/// `out` samples over `len` (half-pixel centres, edges clamped).
pub fn bilinear_taps(o: usize, out: usize, len: usize) -> (usize, usize, f32) {
    let src = (o as f32 + 0.5) * len as f32 / out as f32 - 0.5;
    let f = src.floor();
    let lo = (f.max(0.0) as usize).min(len - 1);
    let hi = ((f + 1.0).max(0.0) as usize).min(len - 1);
    (lo, hi, src - f)
}

/// The source index of output `o` (half-pixel centres).
pub fn nearest_tap(o: usize, out: usize, len: usize) -> usize {
    (((o as f32 + 0.5) * len as f32 / out as f32).floor() as usize).min(len - 1)
}

/// The reference resize: each output from its taps.
pub fn resize_reference(op: &Resize2d, x: &[f32], y: &mut [f32]) {
    let (h, w, c) = (op.height, op.width, op.channels);
    let at = |b: usize, iy: usize, ix: usize, ch: usize| x[((b * h + iy) * w + ix) * c + ch];
    let mut out = y.iter_mut();
    for b in 0..op.batch {
        for oy in 0..op.out[0] {
            for ox in 0..op.out[1] {
                for ch in 0..c {
                    let val = match op.mode {
                        ResizeMode::Nearest => at(
                            b,
                            nearest_tap(oy, op.out[0], h),
                            nearest_tap(ox, op.out[1], w),
                            ch,
                        ),
                        ResizeMode::Bilinear => {
                            let (y0, y1, fy) = bilinear_taps(oy, op.out[0], h);
                            let (x0, x1, fx) = bilinear_taps(ox, op.out[1], w);
                            let top = at(b, y0, x0, ch) * (1.0 - fx) + at(b, y0, x1, ch) * fx;
                            let bottom = at(b, y1, x0, ch) * (1.0 - fx) + at(b, y1, x1, ch) * fx;
                            top * (1.0 - fy) + bottom * fy
                        }
                    };
                    if let Some(o) = out.next() {
                        *o = val;
                    }
                }
            }
        }
    }
}
