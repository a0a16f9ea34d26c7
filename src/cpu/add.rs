//! Elementwise sum (residual connections, the detector's pyramid merges).

use super::{CpuOp, Values};
use crate::ops::Add;

/// Values per share of the cores: a detector merge is 260,000 sums, worth
/// both cores; a transformer's residual stays on one (`for_rows`' floor).
const SHARE: usize = 8192;

impl CpuOp for Add {
    fn run_cpu(&self, v: &Values, y: &mut [f32]) {
        let (a, b) = (v.get(self.a), v.get(self.b));
        let n = y.len().min(a.len()).min(b.len());
        super::for_rows(&mut y[..n], SHARE, 2 * n, |i, out| {
            let (a, b) = (&a[i * SHARE..], &b[i * SHARE..]);
            for ((o, &a), &b) in out.iter_mut().zip(a).zip(b) {
                *o = a + b;
            }
        });
    }
}
