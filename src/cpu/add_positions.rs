//! Positional encodings added to tokens.

use super::{CpuOp, Values};
pub use crate::ops::sinusoidal;
use crate::ops::AddPositions;

/// `y[g, p, c] = x[g, p, c] + PE[p, c]` (table `[tokens, width]`, or sinusoidal).
pub fn add_positions(x: &[f32], table: Option<&[f32]>, y: &mut [f32], tokens: usize, width: usize) {
    for (idx, (o, &v)) in y.iter_mut().zip(x).enumerate() {
        let p = (idx / width) % tokens;
        let c = idx % width;
        let pe = match table {
            Some(t) => t[p * width + c],
            None => sinusoidal(p, c, width),
        };
        *o = v + pe;
    }
}

/// The fast path: the table added row by row (models always give one:
/// `Builder::positions` makes the sinusoidal table once, with the graph).
/// Without a table it is made here, once per call.
pub fn add_positions_fast(
    x: &[f32],
    table: Option<&[f32]>,
    y: &mut [f32],
    tokens: usize,
    width: usize,
) {
    let made: Vec<f32>;
    let table = match table {
        Some(t) => t,
        None => {
            made = crate::ops::sinusoidal_table(tokens, width);
            &made
        }
    };
    let seq = tokens * width;
    for (yg, xg) in y.chunks_mut(seq).zip(x.chunks(seq)) {
        for ((o, &v), &pe) in yg.iter_mut().zip(xg).zip(&table[..seq]) {
            *o = v + pe;
        }
    }
}

impl CpuOp for AddPositions {
    fn run_cpu(&self, v: &Values, y: &mut [f32]) {
        let table = self.table.map(|t| v.get(t));
        add_positions_fast(v.get(self.x), table, y, self.tokens, self.width);
    }
}
