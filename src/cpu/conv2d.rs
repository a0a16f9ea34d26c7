//! 2-D convolution, the reference: one output at a time, straight from the
//! formula of `ops::Conv2d` (out-of-image pixels read as zero).

use super::{CpuOp, Values};
use crate::ops::{Conv2d, ConvActivation};

/// The fused activation.
pub fn conv_activate(act: ConvActivation, v: f32) -> f32 {
    match act {
        ConvActivation::None => v,
        ConvActivation::Relu => v.max(0.0),
        ConvActivation::LeakyRelu(slope) => {
            if v >= 0.0 {
                v
            } else {
                slope * v
            }
        }
        ConvActivation::Silu => v * super::unary::sigmoid(v),
    }
}

impl CpuOp for Conv2d {
    fn run_cpu(&self, v: &Values, y: &mut [f32]) {
        let (x, w) = (v.get(self.x), v.get(self.w));
        let bias = self.bias.map(|b| v.get(b));
        let [oh, ow] = self.out_size();
        let [kh, kw] = self.kernel;
        let [sh, sw] = self.stride;
        let (gin, gout) = (self.group_cin(), self.cout / self.groups);
        let mut out = y.iter_mut();
        for b in 0..self.batch {
            for oy in 0..oh {
                for ox in 0..ow {
                    for co in 0..self.cout {
                        let g = co / gout;
                        let mut s = bias.map_or(0.0, |b| b[co]);
                        for ky in 0..kh {
                            // Signed: the padding reaches before the image.
                            let iy = (oy * sh + ky) as isize - self.pad[0] as isize;
                            if iy < 0 || iy >= self.height as isize {
                                continue;
                            }
                            for kx in 0..kw {
                                let ix = (ox * sw + kx) as isize - self.pad[1] as isize;
                                if ix < 0 || ix >= self.width as isize {
                                    continue;
                                }
                                let px = ((b * self.height + iy as usize) * self.width
                                    + ix as usize)
                                    * self.cin
                                    + g * gin;
                                let wk = ((co * kh + ky) * kw + kx) * gin;
                                for ci in 0..gin {
                                    s += x[px + ci] * w[wk + ci];
                                }
                            }
                        }
                        if let Some(o) = out.next() {
                            *o = conv_activate(self.act, s);
                        }
                    }
                }
            }
        }
    }
}
