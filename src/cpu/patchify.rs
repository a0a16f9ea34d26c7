//! im2col for tubelets.

use super::{CpuOp, Values};
use crate::ops::Patchify;

/// `x [B, T, H, W, 3]` → `y [B, nt·nh·nw, 3·kt·kh·kw]`, token order t', h',
/// w' (t' slowest), column order c, a, b, e (Conv3d weights).
pub fn patchify(x: &[f32], y: &mut [f32], batch: usize, dims: [usize; 3], tubelet: [usize; 3]) {
    let [t, h, w] = dims;
    let [kt, kh, kw] = tubelet;
    let (nt, nh, nw) = (t / kt, h / kh, w / kw);
    let cols = 3 * kt * kh * kw;
    let mut r = 0;
    for b in 0..batch {
        for tp in 0..nt {
            for hp in 0..nh {
                for wp in 0..nw {
                    let row = &mut y[r * cols..(r + 1) * cols];
                    let mut col = 0;
                    for c in 0..3 {
                        for a in 0..kt {
                            for bb in 0..kh {
                                for e in 0..kw {
                                    let (ft, fh, fw) = (tp * kt + a, hp * kh + bb, wp * kw + e);
                                    row[col] = x[(((b * t + ft) * h + fh) * w + fw) * 3 + c];
                                    col += 1;
                                }
                            }
                        }
                    }
                    r += 1;
                }
            }
        }
    }
}

impl CpuOp for Patchify {
    fn run_cpu(&self, v: &Values, y: &mut [f32]) {
        let dims = [self.frames, self.height, self.width];
        patchify(v.get(self.x), y, self.batch, dims, self.tubelet);
    }
}
