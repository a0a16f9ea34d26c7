use super::{product, Need, OpInfo, ValueId};

/// LayerNorm over the last axis of `x [rows, width]`, biased variance (as
/// PyTorch and Keras): `y = (x - mean) / sqrt(var + eps) · gamma + beta`.
#[derive(Clone, Debug, PartialEq)]
pub struct LayerNorm {
    /// Input `[rows, width]`.
    pub x: ValueId,
    /// Scale `[width]`.
    pub gamma: ValueId,
    /// Shift `[width]`.
    pub beta: ValueId,
    /// Output `[rows, width]`.
    pub y: ValueId,
    /// Rows.
    pub rows: usize,
    /// Normalised width.
    pub width: usize,
    /// Added to the variance.
    pub eps: f32,
}

impl OpInfo for LayerNorm {
    fn name(&self) -> &'static str {
        "layer_norm"
    }
    fn reads(&self) -> Vec<Need> {
        vec![
            Need::Exactly(self.x, self.rows * self.width),
            Need::Exactly(self.gamma, self.width),
            Need::Exactly(self.beta, self.width),
        ]
    }
    fn output(&self) -> (ValueId, usize) {
        (self.y, self.rows * self.width)
    }
    fn flops(&self) -> u64 {
        8 * product(&[self.rows, self.width])
    }
}
