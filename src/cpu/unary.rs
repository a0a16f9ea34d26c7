//! Elementwise functions: GELU (both forms) and the sigmoid, also used by the
//! kernels that fuse them; their fast paths, and the base-2 exp lanes the
//! softmaxes share (`fma`).

use super::{CpuOp, Values};
use crate::ops::{Activation, Unary, UnaryFn};

/// erf by Abramowitz & Stegun 7.1.26 (|error| ≤ 1.5e-7); the WGSL kernels use
/// the same formula, WGSL having no erf.
pub fn erf(x: f32) -> f32 {
    erf_with(x, f32::exp)
}

/// The formula of [`erf`] with the given `exp` (libm's for the reference,
/// [`exp_fast`] for the fast path).
#[inline(always)]
fn erf_with(x: f32, exp: impl Fn(f32) -> f32) -> f32 {
    let a = x.abs();
    let t = 1.0 / (1.0 + 0.327_591_1 * a);
    let poly = t
        * (0.254_829_6
            + t * (-0.284_496_74 + t * (1.421_413_7 + t * (-1.453_152_1 + t * 1.061_405_4))));
    (1.0 - poly * exp(-a * a)).copysign(x)
}

/// x·Φ(x).
pub fn gelu_erf(x: f32) -> f32 {
    0.5 * x * (1.0 + erf(x * std::f32::consts::FRAC_1_SQRT_2))
}

/// The tanh approximation of GELU.
pub fn gelu_tanh(x: f32) -> f32 {
    const C: f32 = 0.797_884_6; // sqrt(2/π)
    0.5 * x * (1.0 + (C * (x + 0.044_715 * x * x * x)).tanh())
}

/// 1 / (1 + e^−x).
pub fn sigmoid(x: f32) -> f32 {
    1.0 / (1.0 + (-x).exp())
}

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

/// [`gelu_erf`] with [`exp_fast`]: the fast path's GELU.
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

/// Explicit AVX2 + FMA lanes for the fast paths' exps and GELU.
#[cfg(target_arch = "x86_64")]
pub(crate) mod fma {
    use std::arch::x86_64::*;

    /// Whether this CPU runs these lanes: AVX2 and FMA.
    pub(crate) fn available() -> bool {
        std::is_x86_feature_detected!("avx2") && std::is_x86_feature_detected!("fma")
    }

    /// 2^y on eight lanes: clamp to [−125, 127] (NaN kept), n = round(y),
    /// f = y − n in [−½, ½], 2^f by its degree-6 Taylor polynomial in
    /// f · ln 2 (relative error below 2e-7), 2ⁿ added to its exponent bits.
    /// Callers fold their scale and log2 e into the multiply that makes y,
    /// so an exp costs 8 multiply-adds where e^x with a two-part ln 2
    /// reduction costs 12. Base e's reduction guards large |y|; the
    /// softmax's large |y| only weighs a score that rounds to nothing
    /// beside the row's largest, and the GELU's only scales a tail that
    /// 1 − erf has already left (below −125 it gives about 2^−125).
    ///
    /// The polynomial runs in Estrin's form, and 2ⁿ is an integer add, not
    /// a multiply: each exp's chain of dependent steps is about half as
    /// long (24 cycles, not 42), and the attention softmax runs 11 % faster.
    ///
    /// Inlined into its callers (all compiled for AVX2 and FMA): a call
    /// spills the loop's constants, and attention then took 9 % longer.
    ///
    /// # Safety
    /// The CPU has AVX2 and FMA.
    #[inline(always)]
    pub(crate) unsafe fn exp2_8(y: __m256) -> __m256 {
        // The constant first: maxps and minps return their second operand
        // when either is NaN, so a NaN score stays NaN. From −125, 2ⁿ's
        // exponent added to 2^f's (f ≥ −½) stays a normal number.
        let y = _mm256_min_ps(
            _mm256_set1_ps(127.0),
            _mm256_max_ps(_mm256_set1_ps(-125.0), y),
        );
        let n = _mm256_round_ps::<{ _MM_FROUND_TO_NEAREST_INT | _MM_FROUND_NO_EXC }>(y);
        let f = _mm256_sub_ps(y, n);
        let ln2 = std::f64::consts::LN_2;
        // c_k = ln2^k / k!.
        let c = |k: i32| _mm256_set1_ps((ln2.powi(k) / (1..=k).product::<i32>() as f64) as f32);
        let f2 = _mm256_mul_ps(f, f);
        let f4 = _mm256_mul_ps(f2, f2);
        let low = _mm256_fmadd_ps(
            _mm256_fmadd_ps(c(3), f, c(2)),
            f2,
            _mm256_fmadd_ps(c(1), f, c(0)),
        );
        let high = _mm256_fmadd_ps(_mm256_fmadd_ps(c(6), f, c(5)), f, c(4));
        let p = _mm256_fmadd_ps(high, f4, low);
        let two_n = _mm256_slli_epi32::<23>(_mm256_cvtps_epi32(n));
        _mm256_castsi256_ps(_mm256_add_epi32(_mm256_castps_si256(p), two_n))
    }

    /// [`super::gelu_erf_fast`] on eight lanes: the same erf formula, its
    /// division by one reciprocal step (12 bits, then 23 after a Newton
    /// step), its exp from [`exp2_8`].
    #[target_feature(enable = "avx2,fma")]
    pub(crate) fn gelu_erf8(x: __m256) -> __m256 {
        let sign = _mm256_set1_ps(-0.0);
        let z = _mm256_mul_ps(x, _mm256_set1_ps(std::f32::consts::FRAC_1_SQRT_2));
        let a = _mm256_andnot_ps(sign, z);
        let one = _mm256_set1_ps(1.0);
        let d = _mm256_fmadd_ps(_mm256_set1_ps(0.327_591_1), a, one);
        let r = _mm256_rcp_ps(d);
        let t = _mm256_mul_ps(r, _mm256_fnmadd_ps(d, r, _mm256_set1_ps(2.0)));
        let mut p = _mm256_set1_ps(1.061_405_4);
        for c in [-1.453_152_1, 1.421_413_7, -0.284_496_74, 0.254_829_6] {
            p = _mm256_fmadd_ps(p, t, _mm256_set1_ps(c));
        }
        p = _mm256_mul_ps(p, t);
        let y = _mm256_mul_ps(
            _mm256_mul_ps(a, a),
            _mm256_set1_ps(-std::f32::consts::LOG2_E),
        );
        // SAFETY: this function runs only where the CPU has AVX2 and FMA.
        let e = unsafe { exp2_8(y) };
        let erf = _mm256_or_ps(_mm256_fnmadd_ps(p, e, one), _mm256_and_ps(z, sign));
        let half = _mm256_mul_ps(x, _mm256_set1_ps(0.5));
        _mm256_fmadd_ps(half, erf, half)
    }

    /// `y = 1 / (1 + e^−x)`, eight lanes a step (the detector's class scores).
    ///
    /// # Safety
    /// The CPU has AVX2 and FMA.
    #[target_feature(enable = "avx2,fma")]
    pub unsafe fn sigmoid_lanes(x: &[f32], y: &mut [f32]) {
        let (one, c) = (
            _mm256_set1_ps(1.0),
            _mm256_set1_ps(-std::f32::consts::LOG2_E),
        );
        let mut outs = y.chunks_exact_mut(8);
        let mut ins = x.chunks_exact(8);
        for (o, v) in (&mut outs).zip(&mut ins) {
            // SAFETY: `o` and `v` hold eight values each; the CPU has AVX2
            // and FMA (the caller's promise).
            unsafe {
                let e = exp2_8(_mm256_mul_ps(_mm256_loadu_ps(v.as_ptr()), c));
                _mm256_storeu_ps(o.as_mut_ptr(), _mm256_div_ps(one, _mm256_add_ps(one, e)));
            }
        }
        for (o, &v) in outs.into_remainder().iter_mut().zip(ins.remainder()) {
            *o = super::sigmoid_fast(v);
        }
    }

    /// `y = gelu_erf(y + bias)` on every row of `n`, eight lanes a step.
    ///
    /// # Safety
    /// The CPU has AVX2 and FMA.
    #[target_feature(enable = "avx2,fma")]
    pub unsafe fn bias_gelu_rows(y: &mut [f32], n: usize, bias: Option<&[f32]>) {
        for row in y.chunks_mut(n) {
            let mut steps = row.chunks_exact_mut(8);
            for (j, v) in (&mut steps).enumerate() {
                // SAFETY: `v` holds eight values, and so does the bias's
                // step j (the bias is `n` long).
                unsafe {
                    let mut x = _mm256_loadu_ps(v.as_ptr());
                    if let Some(b) = bias {
                        x = _mm256_add_ps(x, _mm256_loadu_ps(b[8 * j..][..8].as_ptr()));
                    }
                    _mm256_storeu_ps(v.as_mut_ptr(), gelu_erf8(x));
                }
            }
            let tail = steps.into_remainder();
            let at = n - tail.len();
            for (j, v) in tail.iter_mut().enumerate() {
                *v = super::gelu_erf_fast(*v + bias.map_or(0.0, |b| b[at + j]));
            }
        }
    }
}

/// The activation a linear layer fuses.
pub fn activate(act: Activation, x: f32) -> f32 {
    match act {
        Activation::None => x,
        Activation::GeluErf => gelu_erf(x),
        Activation::GeluTanh => gelu_tanh(x),
    }
}

/// [`sigmoid`] with [`exp_fast`]: the fast path's sigmoid.
#[inline(always)]
pub fn sigmoid_fast(x: f32) -> f32 {
    1.0 / (1.0 + exp_fast(-x))
}

/// The reference: `y = f(x)` one value at a time through libm.
pub fn unary_reference(f: UnaryFn, x: &[f32], y: &mut [f32]) {
    let f = match f {
        UnaryFn::GeluErf => gelu_erf,
        UnaryFn::GeluTanh => gelu_tanh,
        UnaryFn::Sigmoid => sigmoid,
    };
    for (o, &x) in y.iter_mut().zip(x) {
        *o = f(x);
    }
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
    #[test]
    fn the_exp2_lanes_are_within_2e_7_of_f64_and_keep_nan() {
        if !super::fma::available() {
            return; // no lanes to test: the compiled loops run instead
        }
        let ys: Vec<f32> = (-1250..=1270).map(|i| i as f32 * 0.1 + 0.037).collect();
        for chunk in ys.chunks_exact(8) {
            let mut out = [0f32; 8];
            // SAFETY: the CPU has AVX2 and FMA (checked above); 8 values each side.
            unsafe {
                use std::arch::x86_64::*;
                let y = _mm256_loadu_ps(chunk.as_ptr());
                _mm256_storeu_ps(out.as_mut_ptr(), super::fma::exp2_8(y));
            }
            for (&y, &got) in chunk.iter().zip(&out) {
                let want = 2f64.powf(y as f64);
                let err = ((got as f64 - want) / want).abs();
                assert!(err < 2e-7, "2^{y}: {got} against {want} ({err:e})");
            }
        }
        let mut out = [0f32; 8];
        // SAFETY: as above.
        unsafe {
            use std::arch::x86_64::*;
            let y = _mm256_set1_ps(f32::NAN);
            _mm256_storeu_ps(out.as_mut_ptr(), super::fma::exp2_8(y));
        }
        assert!(out.iter().all(|v| v.is_nan()), "{out:?}");
    }

    #[test]
    fn the_fma_gelu_is_within_2e_7_of_the_reference_and_keeps_nan() {
        if !super::fma::available() {
            return; // no lanes to test; the compiled loops run instead
        }
        let mut xs: Vec<f32> = (-1200..=1200).map(|i| i as f32 * 0.01 + 0.003).collect();
        xs.extend([-100.0, -30.0, 30.0, 100.0, f32::NAN, 0.0, -0.0, 5e-6]);
        xs.resize(xs.len().div_ceil(8) * 8, 1.0);
        let bias: Vec<f32> = (0..xs.len()).map(|j| (j % 3) as f32 * 0.25).collect();
        for b in [None, Some(&bias[..])] {
            let mut got = xs.clone();
            // SAFETY: the CPU has AVX2 and FMA (checked above).
            unsafe { super::fma::bias_gelu_rows(&mut got, xs.len(), b) };
            for (j, (&x, &g)) in xs.iter().zip(&got).enumerate() {
                let want = super::gelu_erf(x + b.map_or(0.0, |b| b[j]));
                if want.is_nan() {
                    assert!(g.is_nan(), "gelu({x}) = {g}");
                } else {
                    assert!(
                        (g - want).abs() <= 2e-7 * want.abs().max(1.0),
                        "gelu({x}): {g} against {want}"
                    );
                }
            }
        }
    }
}
