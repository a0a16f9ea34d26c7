//! Elementwise functions on the fast CPU backend: the fast paths of
//! `reference::unary` (GELU in both forms, the sigmoid) and the scalar
//! activations the fast kernels fuse (a linear layer's, a convolution's),
//! and the base-2 exp lanes the softmaxes share (`fma`).

use super::{CpuOp, Values};
use crate::ops::{Activation, Unary, UnaryFn};

/// erf by Abramowitz & Stegun 7.1.26 with the given `exp` (the fast path
/// passes [`exp_fast`]); `reference::unary::erf` is the same formula with
/// libm's exp, and the WGSL kernels use it too, WGSL having no erf.
#[inline(always)]
fn erf_with(x: f32, exp: impl Fn(f32) -> f32) -> f32 {
    let a = x.abs();
    let t = 1.0 / (1.0 + 0.327_591_1 * a);
    let poly = t
        * (0.254_829_6
            + t * (-0.284_496_74 + t * (1.421_413_7 + t * (-1.453_152_1 + t * 1.061_405_4))));
    (1.0 - poly * exp(-a * a)).copysign(x)
}

// The scalar forms the fast kernels fall back on are the reference's
// (libm's tanh and exp: the fast paths have no vectorised tanh; the fast
// convolutions' epilogues take ReLU6 and SiLU one value at a time).
pub use crate::reference::conv2d::conv_activate;
pub use crate::reference::unary::{gelu_tanh, sigmoid};

/// e^x (saturating above x = 88) without a libm call, so that loops over it vectorise: x = n·ln2 + r,
/// |r| ≤ ln2/2, e^r by its degree-7 Taylor polynomial (relative error below
/// 2e-7 over the f32 range; tests/reference.rs holds it to `f32::exp`).
#[inline(always)]
pub fn exp_fast(x: f32) -> f32 {
    const LN2_HI: f32 = 0.693_145_75;
    const LN2_LO: f32 = 1.428_606_8e-6;
    let x = x.clamp(-87.3, 88.0);
    // Round to nearest by adding 1.5·2^23: the sum's low mantissa bits then
    // hold n itself (f32::round and `as i32` would stop the loop vectorising).
    const SHIFT: f32 = 12_582_912.0;
    let t = x * std::f32::consts::LOG2_E + SHIFT;
    let n = t - SHIFT;
    let r = x - n * LN2_HI - n * LN2_LO;
    let p = 1.0
        + r * (1.0
            + r * (0.5
                + r * (1.0 / 6.0
                    + r * (1.0 / 24.0 + r * (1.0 / 120.0 + r * (1.0 / 720.0 + r / 5040.0))))));
    // 2^n from the exponent bits: n + 127 is in [1, 254] after the clamp.
    let biased = t.to_bits().wrapping_sub(SHIFT.to_bits()).wrapping_add(127);
    p * f32::from_bits(biased << 23)
}

/// `reference::unary::gelu_erf` with [`exp_fast`]: the fast path's GELU.
#[inline(always)]
pub fn gelu_erf_fast(x: f32) -> f32 {
    0.5 * x * (1.0 + erf_with(x * std::f32::consts::FRAC_1_SQRT_2, exp_fast))
}

/// `row[j] = act(row[j] + bias[j])` in place, in loops the compiler
/// vectorises (one per activation, no call per element).
#[inline(always)]
pub fn bias_activate(row: &mut [f32], bias: Option<&[f32]>, act: Activation) {
    match (bias, act) {
        (None, Activation::None) => {}
        (Some(b), Activation::None) => row.iter_mut().zip(b).for_each(|(v, b)| *v += b),
        (Some(b), Activation::GeluErf) => row
            .iter_mut()
            .zip(b)
            .for_each(|(v, b)| *v = gelu_erf_fast(*v + b)),
        (None, Activation::GeluErf) => row.iter_mut().for_each(|v| *v = gelu_erf_fast(*v)),
        (b, Activation::GeluTanh) => {
            for (j, v) in row.iter_mut().enumerate() {
                *v = gelu_tanh(*v + b.map_or(0.0, |b| b[j]));
            }
        }
    }
}

/// [`bias_activate`] on every row of `n` values of `y`; the erf GELU on
/// explicit FMA lanes where the CPU has them (`fma::bias_gelu_rows`: the
/// compiler fuses no multiply into an add by itself).
pub fn bias_activate_rows(y: &mut [f32], n: usize, bias: Option<&[f32]>, act: Activation) {
    #[cfg(target_arch = "x86_64")]
    if act == Activation::GeluErf && fma::available() {
        // SAFETY: the CPU has AVX2 and FMA (checked above).
        return unsafe { fma::bias_gelu_rows(y, n, bias) };
    }
    wide_rows(y, n, bias, act);
}

super::wide_fn! {
    /// [`bias_activate`] on every row, in the widest vectors the compiler may use.
    pub fn wide_rows(y: &mut [f32], n: usize, bias: Option<&[f32]>, act: Activation) {
        for row in y.chunks_mut(n) {
            bias_activate(row, bias, act);
        }
    }
}

/// Explicit lanes for the fast paths' exps and GELU, written once over
/// [`Lanes`](super::lanes::Lanes) and run 16 lanes wide with AVX-512, 8
/// with AVX2 + FMA.
#[cfg(target_arch = "x86_64")]
pub(crate) mod fma {
    use super::super::lanes::{F32x16, F32x8, Lanes};

    /// Whether this CPU runs these lanes: AVX2 and FMA (every CPU with
    /// AVX-512 has them).
    pub(crate) fn available() -> bool {
        F32x8::available()
    }

    /// 2^y: clamp to [−125, 127] (NaN kept), then [`exp2_clamped`].
    ///
    /// # Safety
    /// The CPU has `L`'s instruction set.
    #[inline(always)]
    pub(crate) unsafe fn exp2<L: Lanes>(y: L) -> L {
        // SAFETY: the caller's promise. The constant first: minps returns
        // its second operand when either is NaN, so a NaN stays NaN.
        unsafe { exp2_nonpositive(L::splat(127.0).min(y)) }
    }

    /// [`exp2`] for the y ≤ 0 of every softmax and of the GELU's e^−x²
    /// (exact for any y ≤ 127): without the upper clamp, which would be
    /// one more step in each of their lanes and change nothing.
    ///
    /// # Safety
    /// The CPU has `L`'s instruction set.
    #[inline(always)]
    pub(crate) unsafe fn exp2_nonpositive<L: Lanes>(y: L) -> L {
        // SAFETY: the caller's promise. As in `exp2`, a NaN passes maxps.
        // From −125, 2ⁿ's exponent added to 2^f's (f ≥ −½) stays a normal
        // number.
        unsafe { exp2_clamped(L::splat(-125.0).max(y)) }
    }

    /// 2^y for y in [−125, 127] (or NaN): n = round(y), f = y − n in
    /// [−½, ½], 2^f by a degree-5 polynomial fitted to it (relative error
    /// 1.1e-7, 1.9e-7 as evaluated in f32; its constant term is exactly 1,
    /// so 2⁰ = 1), 2ⁿ added to its exponent bits. Callers fold their scale
    /// and log2 e into the multiply that makes y, so an exp costs 7
    /// multiply-adds where e^x with a two-part ln 2 reduction costs 12.
    /// Base e's reduction guards large |y|; the softmax's large |y| only
    /// weighs a score that rounds to nothing beside the row's largest, and
    /// the GELU's only scales a tail that 1 − erf has already left (below
    /// −125 it gives about 2^−125).
    ///
    /// The polynomial runs in Estrin's form, n comes from adding and
    /// subtracting 1.5 · 2²³ (two adds, on the pipes the multiply-adds
    /// leave free, in place of a rounding), and 2ⁿ is an integer add, not a
    /// multiply. Against a degree-6 Taylor polynomial, a rounding and both
    /// clamps, an exp over a block of scores took 0.244 ns, not 0.284 (in
    /// a micro-benchmark on 8 lanes; attention as a whole gained under 1 %).
    ///
    /// Inlined into its callers (each compiled for its lanes): a call
    /// spills the loop's constants, and attention then took 9 % longer.
    ///
    /// # Safety
    /// The CPU has `L`'s instruction set.
    #[inline(always)]
    unsafe fn exp2_clamped<L: Lanes>(y: L) -> L {
        // SAFETY: the caller's promise; no memory is touched.
        unsafe {
            let shift = L::splat(12_582_912.0);
            let n = y.add(shift).sub(shift);
            let f = y.sub(n);
            let f2 = f.mul(f);
            let low = L::splat(EXP2_POLY[1]).mul_add(f, L::splat(EXP2_POLY[0]));
            let mid = L::splat(EXP2_POLY[3]).mul_add(f, L::splat(EXP2_POLY[2]));
            let high = L::splat(EXP2_POLY[5]).mul_add(f, L::splat(EXP2_POLY[4]));
            high.mul_add(f2, mid).mul_add(f2, low).times_pow2(n)
        }
    }

    /// 2^f ≈ Σ c_k f^k on [−½, ½]: c₀ held at 1, the others fitted to the
    /// relative error at 4,000 Chebyshev points by least squares, each
    /// point's weight raised by its error for 80 rounds (a discrete
    /// minimax); the f32 coefficients' largest relative error over 200,001
    /// points is 1.08e-7. (c₁ is the fit's, one unit in the last place
    /// below ln 2 in f32.)
    #[allow(clippy::approx_constant)]
    const EXP2_POLY: [f32; 6] = [
        1.0,
        0.693_147,
        0.240_222_42,
        0.055_507_336,
        0.009_671_513,
        0.001_326_472_8,
    ];

    /// [`super::gelu_erf_fast`] on `L`'s lanes: the same erf formula, its
    /// division by one approximate reciprocal (12 bits with AVX2, 14 with
    /// AVX-512) and a Newton step, its exp from [`exp2_nonpositive`].
    ///
    /// # Safety
    /// The CPU has `L`'s instruction set.
    #[inline(always)]
    unsafe fn gelu_erf<L: Lanes>(x: L) -> L {
        // SAFETY: the caller's promise; no memory is touched.
        unsafe {
            let z = x.mul(L::splat(std::f32::consts::FRAC_1_SQRT_2));
            let a = z.abs();
            let one = L::splat(1.0);
            let d = L::splat(0.327_591_1).mul_add(a, one);
            let r = d.recip_approx();
            let t = r.mul(d.neg_mul_add(r, L::splat(2.0)));
            let mut p = L::splat(1.061_405_4);
            for c in [-1.453_152_1, 1.421_413_7, -0.284_496_74, 0.254_829_6] {
                p = p.mul_add(t, L::splat(c));
            }
            p = p.mul(t);
            let y = a.mul(a).mul(L::splat(-std::f32::consts::LOG2_E));
            let erf = p.neg_mul_add(exp2_nonpositive(y), one).with_sign_of(z);
            let half = x.mul(L::splat(0.5));
            half.mul_add(erf, half)
        }
    }

    /// `y = 1 / (1 + e^−x)`, eight lanes a step (the detector's class
    /// scores, the models' probabilities: too few values for wider lanes
    /// to matter), the last few values too, padded to eight: a value's
    /// result does not depend on where it lies in the batch (a window
    /// scored alone reads the same as in a batch).
    ///
    /// # Safety
    /// The CPU has AVX2 and FMA.
    #[target_feature(enable = "avx2,fma")]
    pub unsafe fn sigmoid_lanes(x: &[f32], y: &mut [f32]) {
        let mut outs = y.chunks_exact_mut(8);
        let mut ins = x.chunks_exact(8);
        for (o, v) in (&mut outs).zip(&mut ins) {
            let v: &[f32; 8] = v.try_into().unwrap();
            o.copy_from_slice(&sigmoid8(v));
        }
        let (tail, rest) = (ins.remainder(), outs.into_remainder());
        if !tail.is_empty() {
            let mut lanes = [0f32; 8];
            lanes[..tail.len()].copy_from_slice(tail);
            rest.copy_from_slice(&sigmoid8(&lanes)[..tail.len()]);
        }
    }

    /// [`sigmoid_lanes`] on eight values.
    #[target_feature(enable = "avx2,fma")]
    #[inline]
    fn sigmoid8(x: &[f32; 8]) -> [f32; 8] {
        let mut y = [0f32; 8];
        // SAFETY: `x` and `y` hold eight values each; this function runs
        // only where the CPU has AVX2 and FMA.
        unsafe {
            let v = F32x8::load(x.as_ptr()).mul(F32x8::splat(-std::f32::consts::LOG2_E));
            let one = F32x8::splat(1.0);
            let s = one.div(one.add(exp2(v)));
            s.store(y.as_mut_ptr());
        }
        y
    }

    /// `y = gelu_erf(y + bias)` on every row of `n`: four vectors a step
    /// (64 lanes with AVX-512, 32 with AVX2), then one, then one value at a
    /// time. A GELU is one long chain of dependent steps (a reciprocal, a
    /// polynomial, an exp), so four of them apart in each step keep the
    /// pipes busy where one left them waiting (spatiotemporal-224's fc1
    /// layers, GELU included, took 2 % less time on 8 lanes).
    ///
    /// # Safety
    /// The CPU has AVX2 and FMA.
    pub unsafe fn bias_gelu_rows(y: &mut [f32], n: usize, bias: Option<&[f32]>) {
        if F32x16::available() {
            // SAFETY: the CPU has AVX-512F (checked), AVX2 and FMA.
            return unsafe { bias_gelu_rows_avx512(y, n, bias) };
        }
        // SAFETY: the caller's promise.
        unsafe { bias_gelu_rows_avx2(y, n, bias) }
    }

    /// [`bias_gelu_rows`] on 16 lanes.
    ///
    /// # Safety
    /// The CPU has AVX-512F, AVX2 and FMA.
    #[target_feature(enable = "avx512f,avx2,fma")]
    pub(crate) unsafe fn bias_gelu_rows_avx512(y: &mut [f32], n: usize, bias: Option<&[f32]>) {
        // SAFETY: this function's promise.
        unsafe { gelu_rows::<F32x16>(y, n, bias) }
    }

    /// [`bias_gelu_rows`] on 8 lanes.
    ///
    /// # Safety
    /// The CPU has AVX2 and FMA.
    #[target_feature(enable = "avx2,fma")]
    pub(crate) unsafe fn bias_gelu_rows_avx2(y: &mut [f32], n: usize, bias: Option<&[f32]>) {
        // SAFETY: this function's promise.
        unsafe { gelu_rows::<F32x8>(y, n, bias) }
    }

    /// [`bias_gelu_rows`] on `L`'s lanes (no closure holds a vector: one
    /// would not be compiled for the caller's instruction set).
    ///
    /// # Safety
    /// The CPU has `L`'s instruction set.
    #[inline(always)]
    unsafe fn gelu_rows<L: Lanes>(y: &mut [f32], n: usize, bias: Option<&[f32]>) {
        let bias = bias.map(|b| &b[..n]);
        let w = L::N;
        for row in y.chunks_mut(n) {
            let len = row.len();
            let mut fours = row.chunks_exact_mut(4 * w);
            for (j, v) in (&mut fours).enumerate() {
                let mut g = [L::splat(0.0); 4];
                for (h, g) in g.iter_mut().enumerate() {
                    // SAFETY: the caller's promise; `v` holds 4 · N values.
                    *g =
                        unsafe { gelu_erf(load_biased::<L>(&v[w * h..], bias, 4 * w * j + w * h)) };
                }
                for (h, g) in g.iter().enumerate() {
                    // SAFETY: as above.
                    unsafe { g.store(v[w * h..].as_mut_ptr()) };
                }
            }
            let done = len - fours.into_remainder().len();
            let rest = &mut row[done..];
            let mut ones = rest.chunks_exact_mut(w);
            for (j, v) in (&mut ones).enumerate() {
                // SAFETY: the caller's promise; `v` holds N values.
                unsafe { gelu_erf(load_biased::<L>(v, bias, done + w * j)).store(v.as_mut_ptr()) };
            }
            let tail = ones.into_remainder();
            let at = len - tail.len();
            for (j, v) in tail.iter_mut().enumerate() {
                *v = super::gelu_erf_fast(*v + bias.map_or(0.0, |b| b[at + j]));
            }
        }
    }

    /// The first `N` values of `v`, plus `bias[at..at + N]` when given.
    ///
    /// # Safety
    /// The CPU has `L`'s instruction set.
    #[inline(always)]
    unsafe fn load_biased<L: Lanes>(v: &[f32], bias: Option<&[f32]>, at: usize) -> L {
        let v = &v[..L::N];
        // SAFETY: `v` holds N values, and so does the bias slice; the
        // caller's promise.
        unsafe {
            let x = L::load(v.as_ptr());
            match bias {
                Some(b) => x.add(L::load(b[at..][..L::N].as_ptr())),
                None => x,
            }
        }
    }
}

/// [`sigmoid`] with [`exp_fast`]: the fast path's sigmoid.
#[inline(always)]
pub fn sigmoid_fast(x: f32) -> f32 {
    1.0 / (1.0 + exp_fast(-x))
}

/// The fast path: the sigmoid on explicit FMA lanes where the CPU has them
/// (`fma::sigmoid_lanes`), else [`unary_wide`].
pub fn unary_fast(f: UnaryFn, x: &[f32], y: &mut [f32]) {
    #[cfg(target_arch = "x86_64")]
    if f == UnaryFn::Sigmoid && fma::available() {
        // SAFETY: the CPU has AVX2 and FMA (checked above).
        return unsafe { fma::sigmoid_lanes(x, y) };
    }
    unary_wide(f, x, y);
}

super::wide_fn! {
    /// `y = f(x)` in loops that vectorise (`exp_fast`); the tanh GELU stays
    /// on libm's tanh.
    pub fn unary_wide(f: UnaryFn, x: &[f32], y: &mut [f32]) {
        let pairs = y.iter_mut().zip(x);
        match f {
            UnaryFn::Sigmoid => pairs.for_each(|(o, &x)| *o = sigmoid_fast(x)),
            UnaryFn::GeluErf => pairs.for_each(|(o, &x)| *o = gelu_erf_fast(x)),
            UnaryFn::GeluTanh => pairs.for_each(|(o, &x)| *o = gelu_tanh(x)),
        }
    }
}

impl CpuOp for Unary {
    fn run_cpu(&self, v: &Values, y: &mut [f32]) {
        unary_fast(self.f, v.get(self.x), y);
    }
}

#[cfg(all(test, target_arch = "x86_64"))]
mod tests {
    use crate::cpu::lanes::{F32x16, F32x8, Lanes};

    /// `2^y` of each of `ys` on `L`'s lanes, through [`super::fma::exp2`]
    /// or, with `nonpositive`, [`super::fma::exp2_nonpositive`]; the last
    /// chunk padded with zeros.
    ///
    /// # Safety
    /// The CPU has `L`'s instruction set.
    #[inline(always)]
    unsafe fn exp2_all<L: Lanes>(ys: &[f32], nonpositive: bool) -> Vec<f32> {
        let mut out = vec![0f32; ys.len().next_multiple_of(L::N)];
        for (chunk, o) in ys.chunks(L::N).zip(out.chunks_mut(L::N)) {
            let mut y = [0f32; 16];
            y[..chunk.len()].copy_from_slice(chunk);
            // SAFETY: the caller's promise; `y` and `o` hold N values.
            unsafe {
                let y = L::load(y.as_ptr());
                let e = match nonpositive {
                    true => super::fma::exp2_nonpositive(y),
                    false => super::fma::exp2(y),
                };
                e.store(o.as_mut_ptr());
            }
        }
        out.truncate(ys.len());
        out
    }

    #[target_feature(enable = "avx2,fma")]
    unsafe fn exp2_8(ys: &[f32], nonpositive: bool) -> Vec<f32> {
        // SAFETY: this function's promise.
        unsafe { exp2_all::<F32x8>(ys, nonpositive) }
    }

    #[target_feature(enable = "avx512f,avx2,fma")]
    unsafe fn exp2_16(ys: &[f32], nonpositive: bool) -> Vec<f32> {
        // SAFETY: this function's promise.
        unsafe { exp2_all::<F32x16>(ys, nonpositive) }
    }

    /// `exp2_8` or `exp2_16`.
    type Exp2 = unsafe fn(&[f32], bool) -> Vec<f32>;

    /// The lane widths this CPU runs, each with its exps.
    fn exp2_widths() -> Vec<(usize, Exp2)> {
        let mut widths: Vec<(usize, Exp2)> = Vec::new();
        if F32x8::available() {
            widths.push((8, exp2_8));
        }
        if F32x16::available() {
            widths.push((16, exp2_16));
        }
        widths
    }

    #[test]
    fn the_exp2_lanes_are_within_2e_7_of_f64_and_keep_nan() {
        if !super::fma::available() {
            return; // no lanes to test: the compiled loops run instead
        }
        for (width, exp2) in exp2_widths() {
            // Both entries; the one without the upper clamp on y ≤ 0 only.
            for (nonpositive, top) in [(false, 1269), (true, 0)] {
                let ys: Vec<f32> = (-1250..=top).map(|i| i as f32 * 0.1 + 0.037).collect();
                // SAFETY: the CPU runs this width (`exp2_widths`).
                let got = unsafe { exp2(&ys, nonpositive) };
                for (&y, &got) in ys.iter().zip(&got) {
                    let want = 2f64.powf(y as f64);
                    let err = ((got as f64 - want) / want).abs();
                    assert!(
                        err < 2e-7,
                        "{width} lanes, 2^{y}: {got} against {want} ({err:e})"
                    );
                }
                // SAFETY: as above.
                let nan = unsafe { exp2(&[f32::NAN; 16], nonpositive) };
                assert!(nan.iter().all(|v| v.is_nan()), "{width} lanes: {nan:?}");
            }
        }
    }

    #[test]
    fn the_sigmoid_lanes_give_a_value_the_same_result_wherever_it_lies() {
        if !super::fma::available() {
            return; // no lanes to test; the compiled loops run instead
        }
        let xs: Vec<f32> = (0..2001).map(|i| i as f32 * 0.011 - 11.0).collect();
        let run = |x: &[f32]| {
            let mut y = vec![0f32; x.len()];
            // SAFETY: the CPU has AVX2 and FMA (checked above).
            unsafe { super::fma::sigmoid_lanes(x, &mut y) };
            y
        };
        let whole = run(&xs);
        for (x, y) in xs.iter().zip(&whole) {
            assert!(
                (y - crate::reference::unary::sigmoid(*x)).abs() <= 2e-7,
                "sigmoid({x}) = {y}"
            );
        }
        for skip in 1..8 {
            assert_eq!(run(&xs[skip..]), whole[skip..], "from value {skip}");
        }
        for (x, y) in xs.iter().zip(&whole) {
            assert_eq!(run(&[*x])[0], *y, "sigmoid({x}) alone");
        }
    }

    #[test]
    fn the_fma_gelu_is_within_2e_7_of_the_reference_and_keeps_nan() {
        if !super::fma::available() {
            return; // no lanes to test; the compiled loops run instead
        }
        let mut xs: Vec<f32> = (-1200..=1200).map(|i| i as f32 * 0.01 + 0.003).collect();
        xs.extend([-100.0, -30.0, 30.0, 100.0, f32::NAN, 0.0, -0.0, 5e-6]);
        // Rows of 91: with 8 lanes two steps of 32, three of 8 and 3 alone;
        // with 16 lanes a step of 64, one of 16 and 11 alone.
        xs.resize(91 * 27, 1.0);
        let bias: Vec<f32> = (0..xs.len()).map(|j| (j % 3) as f32 * 0.25).collect();
        type Rows = unsafe fn(&mut [f32], usize, Option<&[f32]>);
        let mut widths: Vec<(usize, Rows)> = vec![(8, super::fma::bias_gelu_rows_avx2)];
        if F32x16::available() {
            widths.push((16, super::fma::bias_gelu_rows_avx512));
        }
        for (width, rows) in widths {
            for (n, b) in [
                (xs.len(), None),
                (xs.len(), Some(&bias[..])),
                (91, Some(&bias[..91])),
            ] {
                let mut got = xs.clone();
                // SAFETY: the CPU runs this width (checked above).
                unsafe { rows(&mut got, n, b) };
                for (j, (&x, &g)) in xs.iter().zip(&got).enumerate() {
                    let want = crate::reference::unary::gelu_erf(x + b.map_or(0.0, |b| b[j % n]));
                    if want.is_nan() {
                        assert!(g.is_nan(), "{width} lanes: gelu({x}) = {g}");
                    } else {
                        assert!(
                            (g - want).abs() <= 2e-7 * want.abs().max(1.0),
                            "{width} lanes: gelu({x}), row length {n}: {g} against {want}"
                        );
                    }
                }
            }
        }
    }
}
