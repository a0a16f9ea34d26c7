use super::{product, Need, OpInfo, ValueId};

/// Mean over the tokens of `x [groups, tokens, width]` into `y [groups,
/// width]`, optionally skipping token 0 (the CLS).
#[derive(Clone, Debug, PartialEq)]
pub struct MeanPool {
    /// Input `[groups, tokens, width]`.
    pub x: ValueId,
    /// Output `[groups, width]`.
    pub y: ValueId,
    /// Sequences.
    pub groups: usize,
    /// Tokens per sequence.
    pub tokens: usize,
    /// Channels.
    pub width: usize,
    /// Leave token 0 (the CLS) out.
    pub skip_first: bool,
}

impl OpInfo for MeanPool {
    fn name(&self) -> &'static str {
        "mean_pool"
    }
    fn reads(&self) -> Vec<Need> {
        vec![Need::Exactly(
            self.x,
            self.groups * self.tokens * self.width,
        )]
    }
    fn output(&self) -> (ValueId, usize) {
        (self.y, self.groups * self.width)
    }
    fn flops(&self) -> u64 {
        product(&[self.groups, self.tokens, self.width])
    }
}
