//! Max-pooling and resizing one output row at a time: the fast paths of
//! `reference::pool_resize`. Channels are innermost, so every
//! window tap or resize tap is one contiguous run of `channels` values
//! (vectorised by the compiler), and rows are spread over the cores. Each
//! output is computed with the reference's operations in the reference's
//! order, so the two agree exactly (`tests/reference.rs`).

use super::for_rows;
use crate::ops::{bilinear_taps, nearest_tap, MaxPool2d, Resize2d, ResizeMode};

/// The input index of window position `i` after `pad`, if inside `len`.
fn tap(i: usize, pad: usize, len: usize) -> Option<usize> {
    i.checked_sub(pad).filter(|&i| i < len)
}

/// `ops::MaxPool2d`: windows that hold only padding give −∞, as the reference.
pub fn max_pool(op: &MaxPool2d, x: &[f32], y: &mut [f32]) {
    let [oh, ow] = op.out_size();
    let c = op.channels;
    let rows = op.batch * oh;
    let work = rows * ow * c * op.kernel[0] * op.kernel[1];
    for_rows(&mut y[..rows * ow * c], ow * c, work, |r, out| {
        pool_row(op, x, r / oh, r % oh, out);
    });
}

super::wide_fn! {
    /// Output row `oy` of image `b`: the running maximum over the window's
    /// taps, in the reference's order (ky, then kx), in the widest vectors
    /// this CPU has.
    fn pool_row(op: &MaxPool2d, x: &[f32], b: usize, oy: usize, y: &mut [f32]) {
        let c = op.channels;
        let line = op.width * c;
        y.fill(f32::NEG_INFINITY);
        for ky in 0..op.kernel[0] {
            let Some(iy) = tap(oy * op.stride[0] + ky, op.pad[0], op.height) else {
                continue;
            };
            let src = &x[(b * op.height + iy) * line..][..line];
            for (ox, out) in y.chunks_exact_mut(c).enumerate() {
                for kx in 0..op.kernel[1] {
                    let Some(ix) = tap(ox * op.stride[1] + kx, op.pad[1], op.width) else {
                        continue;
                    };
                    for (o, &v) in out.iter_mut().zip(&src[ix * c..][..c]) {
                        *o = o.max(v);
                    }
                }
            }
        }
    }
}

/// `ops::Resize2d`: the column taps once, then each output row from the one
/// or two input rows it samples.
pub fn resize(op: &Resize2d, x: &[f32], y: &mut [f32]) {
    let (h, w, c) = (op.height, op.width, op.channels);
    let [oh, ow] = op.out;
    let rows = op.batch * oh;
    let line = w * c;
    let work = rows * ow * c * 4;
    let image = |r: usize, iy: usize| &x[((r / oh) * h + iy) * line..][..line];
    match op.mode {
        ResizeMode::Nearest => {
            let cols: Vec<usize> = (0..ow).map(|o| nearest_tap(o, ow, w)).collect();
            for_rows(&mut y[..rows * ow * c], ow * c, work, |r, out| {
                let src = image(r, nearest_tap(r % oh, oh, h));
                for (o, &ix) in out.chunks_exact_mut(c).zip(&cols) {
                    o.copy_from_slice(&src[ix * c..][..c]);
                }
            });
        }
        ResizeMode::Bilinear => {
            let cols: Vec<(usize, usize, f32)> = (0..ow).map(|o| bilinear_taps(o, ow, w)).collect();
            for_rows(&mut y[..rows * ow * c], ow * c, work, |r, out| {
                let (y0, y1, fy) = bilinear_taps(r % oh, oh, h);
                let lines = [image(r, y0), image(r, y1)];
                match c {
                    // An RGB frame: three channels a pixel, unrolled.
                    3 => bilinear_row(lines, &cols, fy, out, [0; 3]),
                    _ => bilinear_row(lines, &cols, fy, out, c),
                }
            });
        }
    }
}

/// The pixels of a `C`-channel layout: a fixed count (loops unrolled, no
/// bounds checks) or one known at run time.
trait Pixel: Copy {
    fn channels(self) -> usize;
}

impl Pixel for usize {
    #[inline(always)]
    fn channels(self) -> usize {
        self
    }
}

impl<const C: usize> Pixel for [u8; C] {
    #[inline(always)]
    fn channels(self) -> usize {
        C
    }
}

/// One bilinear output row from its two input lines, the reference's
/// operations in its order.
#[inline(always)]
fn bilinear_row(
    [top, bottom]: [&[f32]; 2],
    cols: &[(usize, usize, f32)],
    fy: f32,
    out: &mut [f32],
    px: impl Pixel,
) {
    let c = px.channels();
    for (o, &(x0, x1, fx)) in out.chunks_exact_mut(c).zip(cols) {
        let taps = (&top[x0 * c..][..c], &top[x1 * c..][..c]);
        let lower = (&bottom[x0 * c..][..c], &bottom[x1 * c..][..c]);
        for (ch, v) in o.iter_mut().enumerate() {
            let t = taps.0[ch] * (1.0 - fx) + taps.1[ch] * fx;
            let u = lower.0[ch] * (1.0 - fx) + lower.1[ch] * fx;
            *v = t * (1.0 - fy) + u * fy;
        }
    }
}
