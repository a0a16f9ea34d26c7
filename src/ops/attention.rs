use super::{product, Need, OpInfo, ValueId};

/// Multi-head attention over `qkv [groups, tokens, 3·d]` (q, k, v side by
/// side, head j in columns j·dh..(j+1)·dh of each), giving `y [groups, tokens, d]`,
/// `d = heads · head_dim`; `causal` lets token i see tokens 0..=i only.
#[derive(Clone, Debug, PartialEq)]
pub struct Attention {
    /// Input `[groups, tokens, 3·d]`.
    pub qkv: ValueId,
    /// Output `[groups, tokens, d]`.
    pub y: ValueId,
    /// Independent sequences.
    pub groups: usize,
    /// Tokens per sequence.
    pub tokens: usize,
    /// Heads.
    pub heads: usize,
    /// Width of one head (d / heads).
    pub head_dim: usize,
    /// Token i sees tokens 0..=i only.
    pub causal: bool,
}

impl Attention {
    fn rows(&self) -> usize {
        self.groups * self.tokens * self.heads * self.head_dim
    }
}

impl OpInfo for Attention {
    fn name(&self) -> &'static str {
        "attention"
    }
    fn reads(&self) -> Vec<Need> {
        vec![Need::Exactly(self.qkv, 3 * self.rows())]
    }
    fn output(&self) -> (ValueId, usize) {
        (self.y, self.rows())
    }
    fn flops(&self) -> u64 {
        4 * product(&[
            self.groups,
            self.heads,
            self.tokens,
            self.tokens,
            self.head_dim,
        ])
    }
}
