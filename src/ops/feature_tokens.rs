use super::{product, Need, OpInfo, ValueId};

/// FT-Transformer tokenizer: `y[r, f, :] = x[r, f] · w[f, :] + b[f, :]` for
/// `x [rows, features]`, `w`, `b [features, width]`.
#[derive(Clone, Debug, PartialEq)]
pub struct FeatureTokens {
    /// Input `[rows, features]`.
    pub x: ValueId,
    /// Weights `[features, width]`.
    pub w: ValueId,
    /// Biases `[features, width]`.
    pub b: ValueId,
    /// Output `[rows, features, width]`.
    pub y: ValueId,
    /// Rows (samples × steps).
    pub rows: usize,
    /// Scalars per row.
    pub features: usize,
    /// Token width.
    pub width: usize,
}

impl OpInfo for FeatureTokens {
    fn name(&self) -> &'static str {
        "feature_tokens"
    }
    fn reads(&self) -> Vec<Need> {
        let table = self.features * self.width;
        vec![
            Need::Exactly(self.x, self.rows * self.features),
            Need::Exactly(self.w, table),
            Need::Exactly(self.b, table),
        ]
    }
    fn output(&self) -> (ValueId, usize) {
        (self.y, self.rows * self.features * self.width)
    }
    fn flops(&self) -> u64 {
        2 * product(&[self.rows, self.features, self.width])
    }
}
