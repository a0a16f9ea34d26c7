//! im2col for tubelets.

use rayon::prelude::*;

use super::{CpuOp, Values};
use crate::ops::Patchify;

/// `x [B, T, H, W, 3]` → `y [B, nt·nh·nw, kt·kh·kw·3]`, token order t', h',
/// w' (t' slowest), each row a tubelet's pixels in memory order (a, b, e, c).
pub fn patchify(x: &[f32], y: &mut [f32], batch: usize, dims: [usize; 3], tubelet: [usize; 3]) {
    let [t, h, w] = dims;
    let [kt, kh, kw] = tubelet;
    let nt = t / kt;
    // One slab: the tokens of one clip's tubelet frame t'.
    let slab = 3 * kt * kh * kw * (h / kh) * (w / kw);
    let one = |(i, ys): (usize, &mut [f32])| {
        let (b, tp) = (i / nt, i % nt);
        slab_rows(x, ys, b * t + tp * kt, dims, tubelet);
    };
    // Rayon's hand-off costs more than copying a little.
    if slab * batch * nt < super::PARALLEL_ELEMENTS {
        y.chunks_mut(slab).enumerate().for_each(one);
    } else {
        y.par_chunks_mut(slab).enumerate().for_each(one);
    }
}

/// The rows of the tubelets starting at frame `f0` (clips and frames
/// counted together): per tubelet, kt·kh runs of 3·kw contiguous values.
pub(crate) fn slab_rows(
    x: &[f32],
    y: &mut [f32],
    f0: usize,
    dims: [usize; 3],
    tubelet: [usize; 3],
) {
    let [_, h, w] = dims;
    let [kt, kh, kw] = tubelet;
    let run = 3 * kw;
    let mut runs = y.chunks_exact_mut(run);
    for hp in 0..h / kh {
        for wp in 0..w / kw {
            for a in 0..kt {
                for bb in 0..kh {
                    let src = (((f0 + a) * h + hp * kh + bb) * w + wp * kw) * 3;
                    let dst = runs.next().expect("y holds every run");
                    dst.copy_from_slice(&x[src..src + run]);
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
