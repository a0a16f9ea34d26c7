//! Softmax along rows, the reference (max subtracted first, as PyTorch).

use super::{CpuOp, Values};
use crate::ops::Softmax;

impl CpuOp for Softmax {
    fn run_cpu(&self, v: &Values, y: &mut [f32]) {
        for (yr, xr) in y
            .chunks_mut(self.width)
            .zip(v.get(self.x).chunks(self.width))
        {
            let max = xr.iter().copied().fold(f32::NEG_INFINITY, f32::max);
            let mut sum = 0.0;
            for (o, &x) in yr.iter_mut().zip(xr) {
                *o = (x - max).exp();
                sum += *o;
            }
            yr.iter_mut().for_each(|o| *o /= sum);
        }
    }
}
