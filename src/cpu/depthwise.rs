//! Depthwise convolution on the CPU (groups = cin = cout, MobileNet's 3×3
//! layers): the fast path beside `conv2d_reference`. Channels are the
//! innermost axis of both the image and the transposed `[kh·kw, C]`
//! weight, so each tap is one contiguous multiply-add over the channels
//! (vectorised by the compiler); output rows are spread over the cores.
//! `tests/reference.rs` holds it to the reference.

use super::conv2d::conv_activate;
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
    let row = ow * c;
    let work = op.batch * oh * row * kh * kw;
    super::for_rows(&mut y[..op.batch * oh * row], row, work, |r, yr| {
        output_row(op, x, &taps, bias, r / oh, r % oh, yr);
    });
}

super::wide_fn! {
    /// Output row `oy` of image `b`, compiled for the widest vectors this
    /// CPU has (each tap's loop over the channels then runs 16 lanes wide
    /// with AVX-512), the activation in one pass over each pixel's channels.
    fn output_row(
        op: &Conv2d,
        x: &[f32],
        taps: &[f32],
        bias: Option<&[f32]>,
        b: usize,
        oy: usize,
        y: &mut [f32],
    ) {
        let [kh, kw] = op.kernel;
        let [sh, sw] = op.stride;
        let c = op.cin;
        for (ox, out) in y.chunks_mut(c).enumerate() {
            match bias {
                Some(bv) => out.copy_from_slice(&bv[..c]),
                None => out.fill(0.0),
            }
            for ky in 0..kh {
                // Signed: the padding reaches before the image.
                let iy = (oy * sh + ky) as isize - op.pad[0] as isize;
                if iy < 0 || iy >= op.height as isize {
                    continue;
                }
                for kx in 0..kw {
                    let ix = (ox * sw + kx) as isize - op.pad[1] as isize;
                    if ix < 0 || ix >= op.width as isize {
                        continue;
                    }
                    let at = ((b * op.height + iy as usize) * op.width + ix as usize) * c;
                    let t = &taps[(ky * kw + kx) * c..(ky * kw + kx + 1) * c];
                    for ((o, &xv), &wv) in out.iter_mut().zip(&x[at..at + c]).zip(t) {
                        *o += xv * wv;
                    }
                }
            }
            activate_in_place(op.act, out);
        }
    }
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
