//! Vector helpers the CPU kernels share, written so the compiler vectorises them.

/// Dot product with eight partial sums, so the compiler can vectorise it.
#[inline(always)]
pub fn dot(a: &[f32], b: &[f32]) -> f32 {
    let mut acc = [0.0f32; 8];
    let ca = a.chunks_exact(8);
    let cb = b.chunks_exact(8);
    let (ra, rb) = (ca.remainder(), cb.remainder());
    for (x, y) in ca.zip(cb) {
        for i in 0..8 {
            acc[i] += x[i] * y[i];
        }
    }
    let mut s: f32 = acc.iter().sum();
    for (x, y) in ra.iter().zip(rb) {
        s += x * y;
    }
    s
}

/// Independent running values `max` and `sum` keep: four 256-bit registers
/// (two 512-bit ones), so consecutive adds or compares do not wait for each
/// other's results (one register of them is a chain bound by the add's
/// latency).
const LANES: usize = 32;

/// The largest value (NaNs ignored; -∞ for none), with [`LANES`] running
/// maxima so the compiler can vectorise it: one running maximum is a chain
/// of dependent compares it must keep in order.
#[inline(always)]
pub fn max(a: &[f32]) -> f32 {
    let pick = |a: f32, b: f32| if b > a { b } else { a };
    let mut acc = [f32::NEG_INFINITY; LANES];
    let c = a.chunks_exact(LANES);
    let rest = c.remainder();
    for x in c {
        for i in 0..LANES {
            acc[i] = pick(acc[i], x[i]);
        }
    }
    acc.into_iter()
        .chain(rest.iter().copied())
        .fold(f32::NEG_INFINITY, pick)
}

/// Sum with [`LANES`] partial sums, so the compiler can vectorise it.
#[inline(always)]
pub fn sum(a: &[f32]) -> f32 {
    let mut acc = [0.0f32; LANES];
    let c = a.chunks_exact(LANES);
    let rest = c.remainder();
    for x in c {
        for i in 0..LANES {
            acc[i] += x[i];
        }
    }
    acc.iter().sum::<f32>() + rest.iter().sum::<f32>()
}
