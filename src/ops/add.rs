use super::{Need, OpInfo, ValueId};

/// `y = a + b` elementwise over `len` elements (residual connections).
#[derive(Clone, Debug, PartialEq)]
pub struct Add {
    /// First operand `[len]`.
    pub a: ValueId,
    /// Second operand `[len]`.
    pub b: ValueId,
    /// Output `[len]`.
    pub y: ValueId,
    /// Elements.
    pub len: usize,
}

impl OpInfo for Add {
    fn name(&self) -> &'static str {
        "add"
    }
    fn reads(&self) -> Vec<Need> {
        vec![
            Need::Exactly(self.a, self.len),
            Need::Exactly(self.b, self.len),
        ]
    }
    fn output(&self) -> (ValueId, usize) {
        (self.y, self.len)
    }
    fn flops(&self) -> u64 {
        self.len as u64
    }
}
