use super::{Need, OpInfo, ValueId};

/// The function a [`Unary`] applies.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum UnaryFn {
    /// x·Φ(x), PyTorch `nn.GELU()`.
    GeluErf,
    /// PyTorch `nn.GELU("tanh")`.
    GeluTanh,
    /// 1 / (1 + e^-x).
    Sigmoid,
}

/// `y[i] = f(x[i])` over `len` elements.
#[derive(Clone, Debug, PartialEq)]
pub struct Unary {
    /// Input `[len]`.
    pub x: ValueId,
    /// Output `[len]`.
    pub y: ValueId,
    /// Elements.
    pub len: usize,
    /// The function.
    pub f: UnaryFn,
}

impl OpInfo for Unary {
    fn name(&self) -> &'static str {
        match self.f {
            UnaryFn::GeluErf => "gelu_erf",
            UnaryFn::GeluTanh => "gelu_tanh",
            UnaryFn::Sigmoid => "sigmoid",
        }
    }
    fn reads(&self) -> Vec<Need> {
        vec![Need::Exactly(self.x, self.len)]
    }
    fn output(&self) -> (ValueId, usize) {
        (self.y, self.len)
    }
    fn flops(&self) -> u64 {
        8 * self.len as u64
    }
}
