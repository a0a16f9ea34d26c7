use super::{product, Need, OpInfo, ValueId};

/// Activation fused into a linear layer.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Activation {
    /// None.
    None,
    /// x·Φ(x), PyTorch `nn.GELU()`.
    GeluErf,
    /// The tanh approximation, PyTorch `nn.GELU("tanh")`, flax `nn.gelu`.
    GeluTanh,
}

/// `y [m, n] = act(x [m, k] · w [n, k]ᵀ + bias [n]) + residual [m, n]`:
/// PyTorch's `[out, in]` weight layout; the residual sum of an encoder block
/// fused in (one pass over y instead of two, one dispatch fewer).
#[derive(Clone, Debug, PartialEq)]
pub struct Linear {
    /// Input `[m, k]`.
    pub x: ValueId,
    /// Weight `[n, k]` (PyTorch layout).
    pub w: ValueId,
    /// Bias `[n]`, if any.
    pub bias: Option<ValueId>,
    /// Output `[m, n]`.
    pub y: ValueId,
    /// Rows.
    pub m: usize,
    /// Input width.
    pub k: usize,
    /// Output width.
    pub n: usize,
    /// Applied after the bias.
    pub act: Activation,
    /// `[m, n]` added after the activation, if any.
    pub residual: Option<ValueId>,
}

impl OpInfo for Linear {
    fn name(&self) -> &'static str {
        "linear"
    }
    fn reads(&self) -> Vec<Need> {
        let mut v = vec![
            Need::Exactly(self.x, self.m * self.k),
            Need::Exactly(self.w, self.n * self.k),
        ];
        v.extend(self.bias.map(|b| Need::Exactly(b, self.n)));
        v.extend(self.residual.map(|r| Need::Exactly(r, self.m * self.n)));
        v
    }
    fn output(&self) -> (ValueId, usize) {
        (self.y, self.m * self.n)
    }
    fn flops(&self) -> u64 {
        2 * product(&[self.m, self.k, self.n])
    }
}
