//! Elementwise sum (residual connections).

use super::{CpuOp, Values};
use crate::ops::Add;

impl CpuOp for Add {
    fn run_cpu(&self, v: &Values, y: &mut [f32]) {
        for ((o, &a), &b) in y.iter_mut().zip(v.get(self.a)).zip(v.get(self.b)) {
            *o = a + b;
        }
    }
}
