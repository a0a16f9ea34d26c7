//! `y[g, p, c] = x[g, p, c] + PE[p, c]` over `[groups, tokens, width]`: PE
//! a learned table `[tokens, width]`, or without one the sinusoidal
//! encoding `PE[p, 2i] = sin(p / 10000^(2i/width))`, `PE[p, 2i+1] = cos(..)`
//! (`ops::sinusoidal`, computed in f32 as the GPU computes it).

use super::{ReferenceOp, Values};
use crate::ops::{sinusoidal, AddPositions};

/// `y = x + PE` over `[groups, tokens, width]` (see the module's doc).
pub fn add_positions(
    x: &[f32],
    table: Option<&[f32]>,
    y: &mut [f32],
    [groups, tokens, width]: [usize; 3],
) {
    for g in 0..groups {
        for p in 0..tokens {
            for c in 0..width {
                let pe = match table {
                    Some(t) => t[p * width + c],
                    None => sinusoidal(p, c, width),
                };
                let i = (g * tokens + p) * width + c;
                y[i] = x[i] + pe;
            }
        }
    }
}

impl ReferenceOp for AddPositions {
    fn run_reference(&self, v: &Values, y: &mut [f32]) {
        let table = self.table.map(|t| v.get(t));
        let shape = [self.groups, self.tokens, self.width];
        add_positions(v.get(self.x), table, y, shape);
    }
}
