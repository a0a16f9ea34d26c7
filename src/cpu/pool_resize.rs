//! Max-pooling and resizing of channels-last images: the ops run the
//! row-wise fast paths of `cpu::pool_fast`, which `tests/reference.rs`
//! holds to `reference::pool_resize` (exactly: same operations, same order).

use super::{CpuOp, Values};
use crate::ops::{MaxPool2d, Resize2d};

impl CpuOp for MaxPool2d {
    fn run_cpu(&self, v: &Values, y: &mut [f32]) {
        super::pool_fast::max_pool(self, v.get(self.x), y);
    }
}

impl CpuOp for Resize2d {
    fn run_cpu(&self, v: &Values, y: &mut [f32]) {
        super::pool_fast::resize(self, v.get(self.x), y);
    }
}
