use super::{product, Need, OpInfo, ValueId};

/// Softmax along the last axis: `y[r, j] = exp(x[r, j] − max_r) / Σ_k exp(x[r, k] − max_r)`
/// over `[rows, width]` (the detector's distance bins; width is small).
#[derive(Clone, Debug, PartialEq)]
pub struct Softmax {
    /// Input `[rows, width]`.
    pub x: ValueId,
    /// Output, as `x`.
    pub y: ValueId,
    /// Rows.
    pub rows: usize,
    /// Values per row.
    pub width: usize,
}

impl OpInfo for Softmax {
    fn name(&self) -> &'static str {
        "softmax"
    }
    fn reads(&self) -> Vec<Need> {
        vec![Need::Exactly(self.x, self.rows * self.width)]
    }
    fn output(&self) -> (ValueId, usize) {
        (self.y, self.rows * self.width)
    }
    fn flops(&self) -> u64 {
        4 * product(&[self.rows, self.width])
    }
    fn check(&self) -> std::result::Result<(), String> {
        if self.width == 0 {
            return Err("width must be at least 1".into());
        }
        Ok(())
    }
}
