use super::{product, Need, OpInfo, ValueId};

/// The recurrent half of a single-layer LSTM (PyTorch gate order i, f, g, o;
/// zero initial state): `xproj [batch, steps, 4h]` already holds
/// `x·W_ihᵀ + bias`, `w_hh` is `[4h, h]`; the output is the last hidden
/// state `y [batch, h]`.
#[derive(Clone, Debug, PartialEq)]
pub struct LstmRecurrent {
    /// Input projections `[batch, steps, 4h]`.
    pub xproj: ValueId,
    /// Recurrent weights `[4h, h]`.
    pub w_hh: ValueId,
    /// Last hidden state `[batch, h]`.
    pub y: ValueId,
    /// Sequences.
    pub batch: usize,
    /// Time steps.
    pub steps: usize,
    /// Hidden size h.
    pub hidden: usize,
}

impl OpInfo for LstmRecurrent {
    fn name(&self) -> &'static str {
        "lstm_recurrent"
    }
    fn reads(&self) -> Vec<Need> {
        let h = self.hidden;
        vec![
            Need::Exactly(self.xproj, self.batch * self.steps * 4 * h),
            Need::Exactly(self.w_hh, 4 * h * h),
        ]
    }
    fn output(&self) -> (ValueId, usize) {
        (self.y, self.batch * self.hidden)
    }
    fn flops(&self) -> u64 {
        let h = self.hidden as u64;
        product(&[self.batch, self.steps]) * (8 * h * h + 12 * h)
    }
}
