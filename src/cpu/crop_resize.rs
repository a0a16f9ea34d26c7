//! Crops and bilinear resizes, as OpenCV's INTER_LINEAR computes them: the
//! CPU has no faster path than the reference's (`reference::crop_resize`),
//! which it runs.

use super::{CpuOp, Values};
use crate::ops::CropResize;

impl CpuOp for CropResize {
    fn run_cpu(&self, v: &Values, y: &mut [f32]) {
        // The reference writes only each crop's target rectangle.
        y.fill(0.0);
        let (frames, table) = (v.get(self.frames), v.get(self.table));
        crate::reference::crop_resize::crop_resize(self, frames, table, y);
    }
}
