//! 2-D convolution over channels-last images, with explicit padding and
//! groups: `x [batch, H, W, cin]`, `w [cout, kh, kw, cin/G]` →
//! `y[b, oy, ox, co] = act(bias[co] + Σ_{ky, kx, ci} x[b, oy·sh + ky − top,
//! ox·sw + kx − left, g·cin/G + ci] · w[co, ky, kx, ci])`, g = co's group,
//! pixels outside the image zero (they add nothing), summed in (ky, kx, ci)
//! order; `y [batch, oh, ow, cout]` (`ops::Conv2d::out_size`).

use super::unary::sigmoid;
use super::{ReferenceOp, Values};
use crate::ops::{Conv2d, ConvActivation};

/// The activation a convolution fuses, on one value.
pub fn conv_activate(act: ConvActivation, v: f32) -> f32 {
    match act {
        ConvActivation::None => v,
        ConvActivation::Relu => v.max(0.0),
        ConvActivation::Relu6 => v.clamp(0.0, 6.0),
        ConvActivation::LeakyRelu(slope) => {
            if v >= 0.0 {
                v
            } else {
                slope * v
            }
        }
        ConvActivation::Silu => v * sigmoid(v),
    }
}

/// Output `[b, oy, ox, co]` before the activation: the bias plus the window's sum.
fn output(
    op: &Conv2d,
    x: &[f32],
    w: &[f32],
    bias: Option<&[f32]>,
    [b, oy, ox, co]: [usize; 4],
) -> f32 {
    let [kh, kw] = op.kernel;
    let (gin, gout) = (op.group_cin(), op.cout / op.groups);
    let g = co / gout;
    let mut acc = bias.map_or(0.0, |b| b[co]);
    for ky in 0..kh {
        // Signed: the padding reaches before the image.
        let iy = (oy * op.stride[0] + ky) as isize - op.pad[0] as isize;
        if iy < 0 || iy >= op.height as isize {
            continue;
        }
        for kx in 0..kw {
            let ix = (ox * op.stride[1] + kx) as isize - op.pad[1] as isize;
            if ix < 0 || ix >= op.width as isize {
                continue;
            }
            let px = ((b * op.height + iy as usize) * op.width + ix as usize) * op.cin + g * gin;
            let wk = ((co * kh + ky) * kw + kx) * gin;
            for ci in 0..gin {
                acc += x[px + ci] * w[wk + ci];
            }
        }
    }
    acc
}

/// Every output from the formula (see the module's doc).
pub fn conv2d(op: &Conv2d, x: &[f32], w: &[f32], bias: Option<&[f32]>, y: &mut [f32]) {
    let [oh, ow] = op.out_size();
    let mut i = 0;
    for b in 0..op.batch {
        for oy in 0..oh {
            for ox in 0..ow {
                for co in 0..op.cout {
                    y[i] = conv_activate(op.act, output(op, x, w, bias, [b, oy, ox, co]));
                    i += 1;
                }
            }
        }
    }
}

impl ReferenceOp for Conv2d {
    fn run_reference(&self, v: &Values, y: &mut [f32]) {
        let bias = self.bias.map(|b| v.get(b));
        conv2d(self, v.get(self.x), v.get(self.w), bias, y);
    }
}
