use super::{product, Need, OpInfo, ValueId};

/// `y[g, p, :] = x[g, p, :] + PE[p, :]` over `[groups, tokens, width]`: PE is
/// a learned `table [tokens, width]`, or sinusoidal (computed) without one.
#[derive(Clone, Debug, PartialEq)]
pub struct AddPositions {
    /// Input `[groups, tokens, width]`.
    pub x: ValueId,
    /// Learned table `[tokens, width]`; none for sinusoidal.
    pub table: Option<ValueId>,
    /// Output, as `x`.
    pub y: ValueId,
    /// Sequences.
    pub groups: usize,
    /// Positions per sequence.
    pub tokens: usize,
    /// Channels.
    pub width: usize,
}

/// Sinusoidal PE: `PE[p, 2i] = sin(p / 10000^(2i/d))`, `PE[p, 2i+1] = cos(..)`.
/// Computed in f32 the way the WGSL kernel computes it.
pub fn sinusoidal(p: usize, c: usize, width: usize) -> f32 {
    let i2 = (c - c % 2) as f32;
    let angle = p as f32 * (-(i2 / width as f32) * 10000f32.ln()).exp();
    if c.is_multiple_of(2) {
        angle.sin()
    } else {
        angle.cos()
    }
}

/// The `[tokens, width]` table of [`sinusoidal`].
pub fn sinusoidal_table(tokens: usize, width: usize) -> Vec<f32> {
    (0..tokens * width)
        .map(|i| sinusoidal(i / width, i % width, width))
        .collect()
}

impl AddPositions {
    pub(crate) fn len(&self) -> usize {
        self.groups * self.tokens * self.width
    }
}

impl OpInfo for AddPositions {
    fn name(&self) -> &'static str {
        "add_positions"
    }
    fn reads(&self) -> Vec<Need> {
        let mut v = vec![Need::Exactly(self.x, self.len())];
        v.extend(
            self.table
                .map(|t| Need::Exactly(t, self.tokens * self.width)),
        );
        v
    }
    fn output(&self) -> (ValueId, usize) {
        (self.y, self.len())
    }
    fn flops(&self) -> u64 {
        product(&[self.groups, self.tokens, self.width])
    }
}
