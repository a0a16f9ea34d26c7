//! Depthwise convolution on the CPU (groups = cin = cout, MobileNet's 3×3
//! layers): the fast path beside `conv2d_reference`. Channels are the
//! innermost axis of both the image and the transposed `[kh·kw, C]`
//! weight, so each tap is one contiguous multiply-add over the channels
//! (vectorised by the compiler, the sums of a block of channels kept in
//! registers over the taps); interior pixels take fixed tap offsets, edge
//! pixels their taps inside the image; output rows are spread over the
//! cores. `tests/reference.rs` holds it to the reference.

use super::unary::conv_activate;
use crate::ops::{Conv2d, ConvActivation};

/// Whether [`depthwise`] computes `op`.
pub fn is_depthwise(op: &Conv2d) -> bool {
    op.groups > 1 && op.groups == op.cin && op.groups == op.cout
}

/// `y = act(depthwise(x, w) + bias)`.
///
/// # Panics
/// When `op` is not depthwise ([`is_depthwise`]) or a slice is shorter than
/// its shapes say (the graph checks every operand's length).
pub fn depthwise(op: &Conv2d, x: &[f32], w: &[f32], bias: Option<&[f32]>, y: &mut [f32]) {
    assert!(is_depthwise(op), "depthwise computes groups = cin = cout");
    let [oh, ow] = op.out_size();
    let [kh, kw] = op.kernel;
    let c = op.cin;
    // [C, kh, kw] → [kh·kw, C]: a tap's weights side by side.
    let mut taps = vec![0f32; kh * kw * c];
    for ch in 0..c {
        for t in 0..kh * kw {
            taps[t * c + ch] = w[ch * kh * kw + t];
        }
    }
    // Every tap's (input, weight) offset in a window wholly inside the
    // image, from the window's first input: the same for every row.
    let whole: Vec<(usize, usize)> = (0..kh * kw)
        .map(|t| (((t / kw) * op.width + t % kw) * c, t * c))
        .collect();
    let row = ow * c;
    let work = op.batch * oh * row * kh * kw;
    super::for_rows(&mut y[..op.batch * oh * row], row, work, |r, yr| {
        output_row(op, x, (&taps, &whole), bias, r / oh, r % oh, yr);
    });
}

super::wide_fn! {
    /// Output row `oy` of image `b`, compiled for the widest vectors this
    /// CPU has: each pixel's channels in blocks of 64, 32 or 16 whose sums
    /// stay in registers over every tap (the blocks' loads are the only
    /// memory traffic), then the activation over the pixel's channels.
    fn output_row(
        op: &Conv2d,
        x: &[f32],
        weights: (&[f32], &[(usize, usize)]),
        bias: Option<&[f32]>,
        b: usize,
        oy: usize,
        y: &mut [f32],
    ) {
        // The transposed weight, and every tap's offsets in an interior window.
        let (taps, whole) = weights;
        let [kh, kw] = op.kernel;
        let [sh, sw] = op.stride;
        let c = op.cin;
        let (h, w) = (op.height as isize, op.width as isize);
        let mut edge = Vec::with_capacity(kh * kw);
        // Signed: the padding reaches before the image.
        let iy0 = (oy * sh) as isize - op.pad[0] as isize;
        for (ox, out) in y.chunks_mut(c).enumerate() {
            let ix0 = (ox * sw) as isize - op.pad[1] as isize;
            let interior = iy0 >= 0 && ix0 >= 0 && iy0 + kh as isize <= h && ix0 + kw as isize <= w;
            let (base, inside) = if interior {
                (((b * op.height + iy0 as usize) * op.width + ix0 as usize) * c, whole)
            } else {
                edge.clear();
                for (t, &(_, wt)) in whole.iter().enumerate() {
                    let (iy, ix) = (iy0 + (t / kw) as isize, ix0 + (t % kw) as isize);
                    if (0..h).contains(&iy) && (0..w).contains(&ix) {
                        let at = ((b * op.height + iy as usize) * op.width + ix as usize) * c;
                        edge.push((at, wt));
                    }
                }
                (0, &edge[..])
            };
            // Wide blocks first: a block's lanes are independent chains of
            // adds, so 64 lanes keep four vectors in flight where 16 wait
            // on one (MoveNet's layers of 96 to 960 channels took a fifth
            // to a third less time than in blocks of 16).
            let mut c0 = 0;
            while c0 + 64 <= c {
                let block = &mut out[c0..c0 + 64];
                channel_block::<64>(x, taps, bias, (base, inside), c0, block);
                c0 += 64;
            }
            if c0 + 32 <= c {
                let block = &mut out[c0..c0 + 32];
                channel_block::<32>(x, taps, bias, (base, inside), c0, block);
                c0 += 32;
            }
            while c0 + 16 <= c {
                let block = &mut out[c0..c0 + 16];
                channel_block::<16>(x, taps, bias, (base, inside), c0, block);
                c0 += 16;
            }
            for ch in c0..c {
                channel_block::<1>(x, taps, bias, (base, inside), ch, &mut out[ch..ch + 1]);
            }
            activate_in_place(op.act, out);
        }
    }
}

/// Channels `c0..c0 + L` of one output pixel: the bias, then each tap of
/// `inside` (its input at `base` plus its offset), summed in `L` lanes
/// (registers, once inlined).
#[inline(always)]
fn channel_block<const L: usize>(
    x: &[f32],
    taps: &[f32],
    bias: Option<&[f32]>,
    (base, inside): (usize, &[(usize, usize)]),
    c0: usize,
    out: &mut [f32],
) {
    let mut acc = [0f32; L];
    if let Some(bv) = bias {
        acc.copy_from_slice(&bv[c0..c0 + L]);
    }
    for &(at, t) in inside {
        let at = base + at;
        let (xs, ws) = (&x[at + c0..at + c0 + L], &taps[t + c0..t + c0 + L]);
        for ((a, &xv), &wv) in acc.iter_mut().zip(xs).zip(ws) {
            *a += xv * wv;
        }
    }
    out.copy_from_slice(&acc);
}

/// `v = act(v)`, one match for the whole slice so that the loop inside
/// vectorises (inlined, so it takes the vector width of the caller's code).
#[inline(always)]
fn activate_in_place(act: ConvActivation, v: &mut [f32]) {
    match act {
        ConvActivation::None => {}
        ConvActivation::Relu => v.iter_mut().for_each(|o| *o = o.max(0.0)),
        ConvActivation::Relu6 => v.iter_mut().for_each(|o| *o = o.clamp(0.0, 6.0)),
        ConvActivation::LeakyRelu(s) => v.iter_mut().for_each(|o| {
            if *o < 0.0 {
                *o *= s;
            }
        }),
        _ => v.iter_mut().for_each(|o| *o = conv_activate(act, *o)),
    }
}
