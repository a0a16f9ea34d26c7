//! One vector of f32 lanes as a type per width, so the explicit-lane
//! kernels (the exps, the erf GELU, attention's softmax: the compiler fuses
//! no multiply into an add by itself) are written once and compiled for
//! AVX2 + FMA (8 lanes) and for AVX-512 (16 lanes), each instance inside a
//! function compiled for its instruction set.

use std::arch::x86_64::*;

/// A vector of [`Lanes::N`] f32 values; each method is one or two
/// instructions of its width's instruction set, inlined into the caller.
///
/// # Safety
/// An implementation's methods run only where the CPU has its instruction
/// set, so every method is `unsafe`: call them only inside a function
/// compiled for that set ([`Lanes::available`] tells whether the CPU has it).
pub(crate) unsafe trait Lanes: Copy {
    /// Values per vector.
    const N: usize;
    /// Whether this CPU runs these lanes.
    fn available() -> bool;
    /// Every lane `v`.
    unsafe fn splat(v: f32) -> Self;
    /// `N` values from `p` (unaligned).
    unsafe fn load(p: *const f32) -> Self;
    /// The lanes to `p` (unaligned).
    unsafe fn store(self, p: *mut f32);
    unsafe fn add(self, b: Self) -> Self;
    unsafe fn sub(self, b: Self) -> Self;
    unsafe fn mul(self, b: Self) -> Self;
    /// `self / b`, correctly rounded.
    unsafe fn div(self, b: Self) -> Self;
    /// `self · b + c`, rounded once.
    unsafe fn mul_add(self, b: Self, c: Self) -> Self;
    /// `c − self · b`, rounded once.
    unsafe fn neg_mul_add(self, b: Self, c: Self) -> Self;
    /// The larger of each pair; `b` where either is NaN (x86's maxps).
    unsafe fn max(self, b: Self) -> Self;
    /// The smaller of each pair; `b` where either is NaN (x86's minps).
    unsafe fn min(self, b: Self) -> Self;
    /// `|self|`, by its sign bit.
    unsafe fn abs(self) -> Self;
    /// `self` (non-negative) with `sign`'s sign bit.
    unsafe fn with_sign_of(self, sign: Self) -> Self;
    /// About 1 / `self`, to at least 12 bits.
    unsafe fn recip_approx(self) -> Self;
    /// `self · 2ⁿ` by an integer add to the exponent bits, `n` an integral
    /// float (a NaN `n` converts to 0x8000_0000, whose shift is 0: `self`
    /// kept); the result must stay a normal number.
    unsafe fn times_pow2(self, n: Self) -> Self;
    /// The sum of the lanes.
    unsafe fn sum(self) -> f32;
}

/// Eight lanes of AVX2 + FMA.
#[derive(Clone, Copy)]
pub(crate) struct F32x8(pub(crate) __m256);

/// Sixteen lanes of AVX-512F.
#[derive(Clone, Copy)]
pub(crate) struct F32x16(pub(crate) __m512);

// SAFETY: every method is an AVX2 / FMA intrinsic, called (the trait's
// contract) only where the CPU has them.
unsafe impl Lanes for F32x8 {
    const N: usize = 8;
    fn available() -> bool {
        std::is_x86_feature_detected!("avx2") && std::is_x86_feature_detected!("fma")
    }
    #[inline(always)]
    unsafe fn splat(v: f32) -> Self {
        Self(unsafe { _mm256_set1_ps(v) })
    }
    #[inline(always)]
    unsafe fn load(p: *const f32) -> Self {
        Self(unsafe { _mm256_loadu_ps(p) })
    }
    #[inline(always)]
    unsafe fn store(self, p: *mut f32) {
        unsafe { _mm256_storeu_ps(p, self.0) }
    }
    #[inline(always)]
    unsafe fn add(self, b: Self) -> Self {
        Self(unsafe { _mm256_add_ps(self.0, b.0) })
    }
    #[inline(always)]
    unsafe fn sub(self, b: Self) -> Self {
        Self(unsafe { _mm256_sub_ps(self.0, b.0) })
    }
    #[inline(always)]
    unsafe fn mul(self, b: Self) -> Self {
        Self(unsafe { _mm256_mul_ps(self.0, b.0) })
    }
    #[inline(always)]
    unsafe fn div(self, b: Self) -> Self {
        Self(unsafe { _mm256_div_ps(self.0, b.0) })
    }
    #[inline(always)]
    unsafe fn mul_add(self, b: Self, c: Self) -> Self {
        Self(unsafe { _mm256_fmadd_ps(self.0, b.0, c.0) })
    }
    #[inline(always)]
    unsafe fn neg_mul_add(self, b: Self, c: Self) -> Self {
        Self(unsafe { _mm256_fnmadd_ps(self.0, b.0, c.0) })
    }
    #[inline(always)]
    unsafe fn max(self, b: Self) -> Self {
        Self(unsafe { _mm256_max_ps(self.0, b.0) })
    }
    #[inline(always)]
    unsafe fn min(self, b: Self) -> Self {
        Self(unsafe { _mm256_min_ps(self.0, b.0) })
    }
    #[inline(always)]
    unsafe fn abs(self) -> Self {
        Self(unsafe { _mm256_andnot_ps(_mm256_set1_ps(-0.0), self.0) })
    }
    #[inline(always)]
    unsafe fn with_sign_of(self, sign: Self) -> Self {
        Self(unsafe { _mm256_or_ps(self.0, _mm256_and_ps(sign.0, _mm256_set1_ps(-0.0))) })
    }
    #[inline(always)]
    unsafe fn recip_approx(self) -> Self {
        Self(unsafe { _mm256_rcp_ps(self.0) })
    }
    #[inline(always)]
    unsafe fn times_pow2(self, n: Self) -> Self {
        unsafe {
            let two_n = _mm256_slli_epi32::<23>(_mm256_cvtps_epi32(n.0));
            Self(_mm256_castsi256_ps(_mm256_add_epi32(
                _mm256_castps_si256(self.0),
                two_n,
            )))
        }
    }
    #[inline(always)]
    unsafe fn sum(self) -> f32 {
        let mut lanes = [0f32; 8];
        // SAFETY: `lanes` holds eight values.
        unsafe { self.store(lanes.as_mut_ptr()) };
        lanes.iter().sum()
    }
}

// SAFETY: every method is an AVX-512F intrinsic, called (the trait's
// contract) only where the CPU has them.
unsafe impl Lanes for F32x16 {
    const N: usize = 16;
    /// AVX-512F, with the AVX2 and FMA every such CPU has (the kernels
    /// on these lanes are compiled for all three).
    fn available() -> bool {
        std::is_x86_feature_detected!("avx512f") && F32x8::available()
    }
    #[inline(always)]
    unsafe fn splat(v: f32) -> Self {
        Self(unsafe { _mm512_set1_ps(v) })
    }
    #[inline(always)]
    unsafe fn load(p: *const f32) -> Self {
        Self(unsafe { _mm512_loadu_ps(p) })
    }
    #[inline(always)]
    unsafe fn store(self, p: *mut f32) {
        unsafe { _mm512_storeu_ps(p, self.0) }
    }
    #[inline(always)]
    unsafe fn add(self, b: Self) -> Self {
        Self(unsafe { _mm512_add_ps(self.0, b.0) })
    }
    #[inline(always)]
    unsafe fn sub(self, b: Self) -> Self {
        Self(unsafe { _mm512_sub_ps(self.0, b.0) })
    }
    #[inline(always)]
    unsafe fn mul(self, b: Self) -> Self {
        Self(unsafe { _mm512_mul_ps(self.0, b.0) })
    }
    #[inline(always)]
    unsafe fn div(self, b: Self) -> Self {
        Self(unsafe { _mm512_div_ps(self.0, b.0) })
    }
    #[inline(always)]
    unsafe fn mul_add(self, b: Self, c: Self) -> Self {
        Self(unsafe { _mm512_fmadd_ps(self.0, b.0, c.0) })
    }
    #[inline(always)]
    unsafe fn neg_mul_add(self, b: Self, c: Self) -> Self {
        Self(unsafe { _mm512_fnmadd_ps(self.0, b.0, c.0) })
    }
    #[inline(always)]
    unsafe fn max(self, b: Self) -> Self {
        Self(unsafe { _mm512_max_ps(self.0, b.0) })
    }
    #[inline(always)]
    unsafe fn min(self, b: Self) -> Self {
        Self(unsafe { _mm512_min_ps(self.0, b.0) })
    }
    #[inline(always)]
    unsafe fn abs(self) -> Self {
        Self(unsafe { _mm512_abs_ps(self.0) })
    }
    #[inline(always)]
    unsafe fn with_sign_of(self, sign: Self) -> Self {
        unsafe {
            let bits = _mm512_and_si512(_mm512_castps_si512(sign.0), _mm512_set1_epi32(i32::MIN));
            Self(_mm512_castsi512_ps(_mm512_or_si512(
                _mm512_castps_si512(self.0),
                bits,
            )))
        }
    }
    #[inline(always)]
    unsafe fn recip_approx(self) -> Self {
        Self(unsafe { _mm512_rcp14_ps(self.0) })
    }
    #[inline(always)]
    unsafe fn times_pow2(self, n: Self) -> Self {
        unsafe {
            let two_n = _mm512_slli_epi32::<23>(_mm512_cvtps_epi32(n.0));
            Self(_mm512_castsi512_ps(_mm512_add_epi32(
                _mm512_castps_si512(self.0),
                two_n,
            )))
        }
    }
    #[inline(always)]
    unsafe fn sum(self) -> f32 {
        let mut lanes = [0f32; 16];
        // SAFETY: `lanes` holds sixteen values.
        unsafe { self.store(lanes.as_mut_ptr()) };
        lanes.iter().sum()
    }
}
