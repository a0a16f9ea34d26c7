//! Positional encodings added to tokens.

use super::{CpuOp, Values};
use crate::ops::AddPositions;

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

/// The fast path: the sinusoidal table is made once per call (tokens × width
/// sines, not groups × tokens × width), then added row by row.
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
            made = (0..tokens * width)
                .map(|i| sinusoidal(i / width, i % width, width))
                .collect();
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
