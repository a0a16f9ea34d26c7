//! im2col for tubelets: `x [B, T, H, W, 3]` → `y [B, nt·nh·nw, kt·kh·kw·3]`
//! (nt = T/kt, nh = H/kh, nw = W/kw), row (b, t', h', w') with t' slowest,
//! each row a tubelet's pixels in memory order (a, b, e, c):
//! `y[(b, t', h', w'), (a, b, e, c)] = x[b, t'·kt + a, h'·kh + b, w'·kw + e, c]`.

use super::{ReferenceOp, Values};
use crate::ops::Patchify;

/// The patch rows of `x` into `y` (see the module's doc).
pub fn patchify(x: &[f32], y: &mut [f32], batch: usize, dims: [usize; 3], tubelet: [usize; 3]) {
    let [t, h, w] = dims;
    let [kt, kh, kw] = tubelet;
    let mut out = 0;
    for b in 0..batch {
        for tp in 0..t / kt {
            for hp in 0..h / kh {
                for wp in 0..w / kw {
                    for a in 0..kt {
                        for bb in 0..kh {
                            for e in 0..kw {
                                let (f, r, col) = (tp * kt + a, hp * kh + bb, wp * kw + e);
                                for c in 0..3 {
                                    y[out] = x[(((b * t + f) * h + r) * w + col) * 3 + c];
                                    out += 1;
                                }
                            }
                        }
                    }
                }
            }
        }
    }
}

impl ReferenceOp for Patchify {
    fn run_reference(&self, v: &Values, y: &mut [f32]) {
        let dims = [self.frames, self.height, self.width];
        patchify(v.get(self.x), y, self.batch, dims, self.tubelet);
    }
}
